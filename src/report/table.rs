//! A plain table of strings and its renderings.

use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table {
    pub title: String,
    pub columns: Vec<String>,
    pub rows: Vec<Vec<String>>,
    pub notes: Vec<String>,
}

impl Table {
    pub fn new<S: Into<String>>(title: impl Into<String>, columns: impl IntoIterator<Item = S>) -> Self {
        Self { title: title.into(), columns: columns.into_iter().map(Into::into).collect(), rows: Vec::new(), notes: Vec::new() }
    }

    pub fn push<S: Into<String>>(&mut self, row: impl IntoIterator<Item = S>) {
        self.rows.push(row.into_iter().map(Into::into).collect());
    }

    pub fn note(&mut self, text: impl Into<String>) {
        self.notes.push(text.into());
    }

    pub fn markdown(&self) -> String {
        let mut widths: Vec<usize> = self.columns.iter().map(|c| c.chars().count()).collect();
        for r in &self.rows {
            for (i, c) in r.iter().enumerate() {
                if i < widths.len() {
                    widths[i] = widths[i].max(c.chars().count());
                }
            }
        }
        let line = |cells: &[String]| {
            let parts: Vec<String> = cells.iter().enumerate().map(|(i, c)| format!("{c:<w$}", w = widths.get(i).copied().unwrap_or(0))).collect();
            format!("| {} |\n", parts.join(" | "))
        };
        let mut out = format!("**{}**\n\n", self.title);
        out += &line(&self.columns);
        out += &format!("|{}|\n", widths.iter().map(|w| "-".repeat(w + 2)).collect::<Vec<_>>().join("|"));
        for r in &self.rows {
            out += &line(r);
        }
        for n in &self.notes {
            out += &format!("\n_{n}_\n");
        }
        out
    }

    /// The table as an HTML `<table>` (a caption, a header row and the notes after it).
    pub fn html(&self) -> String {
        let mut out = format!("<table><caption>{}</caption><thead><tr>", escape_html(&self.title));
        for c in &self.columns {
            out += &format!("<th>{}</th>", escape_html(c));
        }
        out += "</tr></thead><tbody>";
        for r in &self.rows {
            out += "<tr>";
            for c in r {
                out += &format!("<td>{}</td>", escape_html(c));
            }
            out += "</tr>";
        }
        out += "</tbody></table>";
        for n in &self.notes {
            out += &format!("<p class=\"note\">{}</p>", escape_html(n));
        }
        out
    }

    pub fn csv(&self) -> String {
        let esc = |c: &String| if c.contains([',', '"', '\n']) { format!("\"{}\"", c.replace('"', "\"\"")) } else { c.clone() };
        let mut out = self.columns.iter().map(esc).collect::<Vec<_>>().join(",") + "\n";
        for r in &self.rows {
            out += &(r.iter().map(esc).collect::<Vec<_>>().join(",") + "\n");
        }
        out
    }

    pub fn latex(&self) -> String {
        let esc = |c: &str| c.replace('\\', "\\textbackslash{}").replace('&', "\\&").replace('%', "\\%").replace('_', "\\_").replace('#', "\\#");
        let mut out = String::from("\\begin{table}[t]\n\\centering\n");
        out += &format!("\\caption{{{}}}\n", esc(&self.title));
        out += &format!("\\begin{{tabular}}{{l{}}}\n\\toprule\n", "c".repeat(self.columns.len().saturating_sub(1)));
        out += &(self.columns.iter().map(|c| esc(c)).collect::<Vec<_>>().join(" & ") + " \\\\\n\\midrule\n");
        for r in &self.rows {
            out += &(r.iter().map(|c| esc(c)).collect::<Vec<_>>().join(" & ") + " \\\\\n");
        }
        out += "\\bottomrule\n\\end{tabular}\n";
        for n in &self.notes {
            out += &format!("\\\\[2pt]{{\\footnotesize {}}}\n", esc(n));
        }
        out += "\\end{table}\n";
        out
    }

    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }
}

/// Text made safe to put in HTML, in an element or a quoted attribute.
pub fn escape_html(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Table {
        let mut t = Table::new("Demo", ["Split", "SR"]);
        t.push(["val_seen", "50.0"]);
        t.push(["val_unseen & more", "12.5"]);
        t.note("synthetic");
        t
    }

    #[test]
    fn renderings() {
        let t = sample();
        insta::assert_snapshot!(t.markdown(), @r"
        **Demo**

        | Split             | SR   |
        |-------------------|------|
        | val_seen          | 50.0 |
        | val_unseen & more | 12.5 |

        _synthetic_
        ");
        assert_eq!(t.csv(), "Split,SR\nval_seen,50.0\nval_unseen & more,12.5\n");
        assert!(t.latex().contains("val\\_unseen \\& more & 12.5 \\\\"));
        assert!(t.json().contains("\"title\": \"Demo\""));
        assert!(t.html().contains("<td>val_unseen &amp; more</td>") && t.html().contains("<p class=\"note\">synthetic</p>"));
    }
}


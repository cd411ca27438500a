//! An ablation's own table, laid out as the papers do: one row per variant, check-mark columns
//! for boolean switches (other switched options print their value), metric columns per split.

use super::paper::{lookup, metric_label, run_value, PaperTable, Provenance};
use super::Table;
use crate::results::AblationSummary;

const DEFAULT_METRICS: [&str; 5] = ["TL", "NE", "OSR", "SR", "SPL"];

/// One metric column: which run row and metric it shows.
struct MetricColumn {
    dataset: Option<String>,
    split: String,
    metric: String,
    label: String,
}

/// The table. With `layout` (the paper's table) its splits and metric order are used; without
/// it, every (dataset, split) the runs have, with TL, NE, OSR, SR, SPL (or the config's metrics).
pub fn ablation_table(result: &AblationSummary, layout: Option<&PaperTable>) -> Table {
    let switches = switch_keys(result);
    let columns = metric_columns(result, layout);
    let mut header = vec!["Variant".to_string()];
    header.extend(switches.iter().map(|k| k.strip_prefix("agent.").unwrap_or(k).to_string()));
    header.extend(columns.iter().map(|c| c.label.clone()));
    let title = match layout {
        Some(t) => format!("{} (layout of {} Table {})", result.name, result.paper.as_deref().unwrap_or("paper"), t.number),
        None => format!("{} (ablation of {})", result.name, result.base),
    };
    let mut t = Table::new(title, header);
    for v in &result.variants {
        let mut cells = vec![v.name.clone()];
        for k in &switches {
            cells.push(match lookup(&v.config, k) {
                Some(toml::Value::Boolean(true)) => "✓".into(),
                Some(toml::Value::Boolean(false)) => String::new(),
                Some(toml::Value::String(s)) => s.clone(),
                Some(other) => other.to_string(),
                None => "(default)".into(),
            });
        }
        for c in &columns {
            let v = run_value(&v.summary, c.dataset.as_deref(), &c.split, &c.metric);
            cells.push(match v {
                None => "–".into(),
                Some(x) if matches!(c.metric.as_str(), "TL" | "NE") => format!("{x:.2}"),
                Some(x) => format!("{x:.1}"),
            });
        }
        t.push(cells);
    }
    if let Some(first) = result.variants.first() {
        for n in Provenance::new(&first.summary, Some(&first.agent_options)).notes() {
            t.note(n);
        }
    }
    t.note("Rates in %, TL and NE in m. ✓: the switch is on; blank: off; (default): the variant leaves it at the agent's default.");
    t
}

/// Every override key of any variant, in order of first appearance.
fn switch_keys(result: &AblationSummary) -> Vec<String> {
    let mut keys: Vec<String> = Vec::new();
    for v in &result.variants {
        for k in v.overrides.keys() {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    keys
}

fn metric_columns(result: &AblationSummary, layout: Option<&PaperTable>) -> Vec<MetricColumn> {
    if let Some(t) = layout {
        let many = t.splits.len() > 1;
        return t
            .splits
            .iter()
            .flat_map(|s| {
                s.metrics.iter().map(move |m| MetricColumn {
                    dataset: t.dataset.clone(),
                    split: s.split.clone(),
                    metric: m.clone(),
                    label: if many { format!("{} {}", s.label, metric_label(m)) } else { metric_label(m).to_string() },
                })
            })
            .collect();
    }
    let mut splits: Vec<(String, String)> = Vec::new();
    for v in &result.variants {
        for r in v.summary.rows.iter().filter(|r| r.language.is_none()) {
            let key = (r.dataset.clone(), r.split.clone());
            if !splits.contains(&key) {
                splits.push(key);
            }
        }
    }
    let datasets = splits.iter().map(|(d, _)| d).collect::<std::collections::BTreeSet<_>>().len();
    let metrics: Vec<String> = if result.metrics.is_empty() { DEFAULT_METRICS.iter().map(|m| m.to_string()).collect() } else { result.metrics.clone() };
    splits
        .iter()
        .flat_map(|(d, s)| {
            let prefix = if datasets > 1 { format!("{d} {s}") } else { s.clone() };
            metrics.iter().map(move |m| MetricColumn { dataset: Some(d.clone()), split: s.clone(), metric: m.clone(), label: format!("{prefix} {}", metric_label(m)) })
        })
        .collect()
}


/// Each variant minus the base (first) variant, per split: the mean paired difference of SR,
/// SPL, OSR, nDTW (points) and NE, TL (metres) with its paired bootstrap 95 % interval, and the
/// episodes whose success flipped.
pub fn difference_table(result: &AblationSummary) -> Table {
    let base = result.differences.first().map(|d| d.base.clone()).unwrap_or_default();
    let mut t = Table::new(
        format!("{}: each variant minus `{base}` (paired over the same episodes, 95 % paired bootstrap intervals)", result.name),
        ["Variant", "Split", "Episodes", "ΔSR", "ΔSPL", "ΔOSR", "ΔnDTW", "ΔNE", "ΔTL", "gained / lost"],
    );
    for d in &result.differences {
        let mut row = vec![d.variant.clone(), format!("{} {}", d.dataset, d.split), d.episodes.to_string()];
        row.extend(delta_cells(&d.metrics));
        row.push(format!("{} / {}", d.gained, d.lost));
        t.push(row);
    }
    t.note("Rates in points, NE and TL in m. An interval that excludes 0 is a difference the episodes support; gained / lost count the episodes whose success flipped.");
    t
}

/// "+mean [+lo, +hi]" of a paired difference, scaled (points for rates); "–" when absent.
fn paired_cell(p: Option<&crate::metrics::PairedDifference>, scale: f64, digits: usize) -> String {
    p.map_or("–".to_string(), |p| format!("{:+.*} [{:+.*}, {:+.*}]", digits, p.mean * scale, digits, p.ci95[0] * scale, digits, p.ci95[1] * scale))
}

/// The ΔSR, ΔSPL, ΔOSR, ΔnDTW (points) and ΔNE, ΔTL (m) cells of a row of paired differences.
fn delta_cells(metrics: &std::collections::BTreeMap<String, crate::metrics::PairedDifference>) -> [String; 6] {
    let cell = |m: &str, scale: f64, digits: usize| paired_cell(metrics.get(m), scale, digits);
    [cell("SR", 100.0, 1), cell("SPL", 100.0, 1), cell("OSR", 100.0, 1), cell("nDTW", 100.0, 1), cell("NE", 1.0, 2), cell("TL", 1.0, 2)]
}

/// `vln compare`: B minus A per split (and language), with the flips and McNemar's p.
pub fn comparison_table(c: &crate::results::comparison::RunComparison) -> Table {
    let mut t = Table::new(
        format!("{} minus {} (paired over the episodes both scored, 95 % paired bootstrap intervals)", c.b.name, c.a.name),
        ["Split", "Language", "Episodes", "ΔSR", "ΔSPL", "ΔOSR", "ΔnDTW", "ΔNE", "ΔTL", "gained / lost", "McNemar p"],
    );
    for g in &c.groups {
        let mut row = vec![format!("{} {}", g.dataset, g.split), g.language.clone().unwrap_or_else(|| "all".into()), g.episodes.to_string()];
        row.extend(delta_cells(&g.metrics));
        row.extend([format!("{} / {}", g.gained.len(), g.lost.len()), format!("{:.3}", g.mcnemar_p)]);
        t.push(row);
    }
    t.note("Rates in points, NE and TL in m. gained / lost: episodes that fail in A and succeed in B, and the other way; McNemar p is the exact two-sided test of those flips.");
    for (run, tag) in [(&c.a, "A"), (&c.b, "B")] {
        t.note(format!("{tag}: {} ({}, agent `{}`, {} episodes{}).", run.name, run.dir.display(), run.agent, run.episodes, if run.complete { "" } else { ", unfinished: no summary yet" }));
    }
    if c.only_a + c.only_b > 0 {
        t.note(format!("Not paired: {} episodes only in A, {} only in B.", c.only_a, c.only_b));
    }
    for g in c.groups.iter().filter(|g| g.language.is_none() && !(g.gained.is_empty() && g.lost.is_empty())) {
        t.note(format!("{} {}: gained {}; lost {}.", g.dataset, g.split, list(&g.gained), list(&g.lost)));
    }
    t
}

fn list(ids: &[String]) -> String {
    if ids.is_empty() {
        "none".into()
    } else {
        ids.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{FormatVersion, RunSummary, SummaryRow, VariantSummary};

    fn summary(split: &str, sr: f64) -> RunSummary {
        let mut s = crate::metrics::aggregate(&[], 0, 0);
        (s.episodes, s.sr, s.tl) = (1, sr, 9.5);
        RunSummary {
            format_version: FormatVersion::CURRENT,
            config_hash: "h".into(),
            models: vec![],
            runtime: None,
            episodes_total: 1,
            name: "v".into(),
            agent: "random".into(),
            convention: "vlnce".into(),
            seed: 0,
            threads: 1,
            episodes_files: vec![],
            data_sources: vec!["vln-synth seed 1".into()],
            rows: vec![SummaryRow { dataset: "r2r-ce".into(), split: split.into(), language: None, summary: s }],
            episodes_run: 1,
            wall_seconds: 1.0,
            episodes_per_second: 1.0,
            agent_stats: serde_json::Value::Null,
            vln_version: "0".into(),
            shard: None,
            merged_from: vec![],
        }
    }

    fn variant(name: &str, overrides: &str, config: &str, sr: f64) -> VariantSummary {
        VariantSummary {
            name: name.into(),
            row: None,
            overrides: toml::from_str(overrides).unwrap(),
            config: toml::from_str(config).unwrap(),
            agent_options: toml::Table::new(),
            run_dir: "r".into(),
            summary: summary("val_unseen", sr),
        }
    }

    #[test]
    fn check_marks_for_booleans_values_for_the_rest() {
        let result = AblationSummary {
            format_version: FormatVersion::CURRENT,
            differences: vec![],
            name: "abl".into(),
            base: "base.toml".into(),
            paper: None,
            table: None,
            metrics: vec![],
            variants: vec![
                variant("off", "\"agent.landmarks.waypoint\" = false", "[agent.landmarks]\nwaypoint = false", 0.25),
                variant("on", "\"agent.landmarks.waypoint\" = true\n\"agent.fusion\" = \"late\"", "[agent]\nfusion = \"late\"\n[agent.landmarks]\nwaypoint = true", 0.5),
            ],
        };
        let t = ablation_table(&result, None);
        assert_eq!(t.columns, ["Variant", "landmarks.waypoint", "fusion", "val_unseen TL", "val_unseen NE", "val_unseen OSR", "val_unseen SR", "val_unseen SPL"]);
        assert_eq!(t.rows[0][..3], ["off", "", "(default)"]);
        assert_eq!(t.rows[1][..3], ["on", "✓", "late"]);
        assert_eq!(t.rows[1][3], "9.50");
        assert_eq!(t.rows[1][6], "50.0");
        assert!(t.markdown().contains("NOT A REPRODUCTION"));
    }
}

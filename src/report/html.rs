//! `vln report`: one self-contained HTML page of a run (nothing is fetched when it is viewed):
//! the summary with bootstrap intervals, a sortable per-episode table, a top-down plot of
//! every episode over its navigability map, the NE histogram and SR by path length, and,
//! when given, a comparison with another run. The page's only script sorts the tables.

use super::plots::{self, Bar, EpisodePlot, Extent};
use super::run_view::{collision_points, ReportError, RunView};
use super::table::escape_html as esc;
use super::{pct, Table, DASH};
use crate::results::comparison::RunComparison;
use crate::results::EpisodeRecord;
use base64::Engine as _;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Width of an episode's plot, pixels.
pub const PLOT_WIDTH: u32 = 300;

const STYLE: &str = r#"
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.5em; color: #222; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.6em 0; } caption { text-align: left; font-weight: 600; padding-bottom: 0.3em; }
th, td { white-space: nowrap; padding: 2px 8px; border-bottom: 1px solid #eee; text-align: right; } th:first-child, td:first-child { text-align: left; }
table.sortable th { cursor: pointer; user-select: none; background: #f5f5f5; }
table.sortable th[data-dir=asc]::after { content: " \25B2"; } table.sortable th[data-dir=desc]::after { content: " \25BC"; }
.note, .meta { color: #555; } .warn { background: #fff3cd; border: 1px solid #e0c060; padding: 0.5em 0.8em; }
.figs { display: flex; flex-wrap: wrap; gap: 14px; } .dist { display: flex; flex-wrap: wrap; gap: 14px; }
figure.ep { margin: 0; width: 300px; font-size: 12px; content-visibility: auto; contain-intrinsic-size: auto 300px auto 420px; } figure.ep figcaption { margin-top: 3px; }
.map { background-size: 100% 100%; image-rendering: pixelated; border: 1px solid #ccc; } .map svg { display: block; }
.ok { color: #1a7f37; font-weight: 600; } .fail { color: #b42318; font-weight: 600; }
.legend span { margin-right: 1.2em; white-space: nowrap; } .legend i { display: inline-block; width: 12px; height: 12px; margin-right: 4px; vertical-align: -1px; }
.instr { color: #444; }
"#;

// Sorts a table by the clicked column: numbers (a cell's data-v) as numbers, the rest as text;
// numbers before text, so excluded episodes (no value) go last in ascending order.
const SCRIPT: &str = r#"
document.querySelectorAll('table.sortable').forEach(function (table) {
  var heads = table.querySelectorAll('th');
  heads.forEach(function (th, col) {
    th.addEventListener('click', function () {
      var asc = th.dataset.dir !== 'asc';
      heads.forEach(function (h) { delete h.dataset.dir; });
      th.dataset.dir = asc ? 'asc' : 'desc';
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y), d;
        if (!isNaN(nx) && !isNaN(ny)) { d = nx - ny; } else if (!isNaN(nx)) { d = -1; } else if (!isNaN(ny)) { d = 1; } else { d = x < y ? -1 : x > y ? 1 : 0; }
        return asc ? d : -d;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
  table.dataset.sortable = 'ready';
});
// A link can carry a sort of the episode table: report.html#sort=NE or #sort=SPL:desc.
(function () {
  var m = /^#sort=([^:]+)(:desc)?$/.exec(decodeURIComponent(location.hash));
  var table = document.getElementById('episodes');
  if (!m || !table) { return; }
  table.querySelectorAll('th').forEach(function (th) {
    if (th.textContent === m[1]) { th.click(); if (m[2]) { th.click(); } }
  });
})();
"#;

/// What went into a page, for the command's message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReportStats {
    pub episodes: usize,
    pub plots: usize,
    pub scenes: usize,
}

/// The summary rows with their bootstrap 95 % intervals.
fn summary_table(view: &RunView) -> Table {
    let mut t = Table::new("Summary (mean [bootstrap 95 % interval]; rates in %, TL and NE in m)", ["Split", "Episodes", "TL", "NE", "OSR", "SR", "SPL", "nDTW", "sDTW"]);
    for row in &view.rows {
        let s = &row.summary;
        let mut cells = vec![row.label(), if s.excluded_unreachable > 0 { format!("{} (+{} excluded)", s.episodes, s.excluded_unreachable) } else { s.episodes.to_string() }];
        if s.scored() {
            let m = |v: f64, ci: [f64; 2]| format!("{v:.2} [{:.2}, {:.2}]", ci[0], ci[1]);
            let r = |v: f64, ci: [f64; 2]| format!("{} [{}, {}]", pct(v), pct(ci[0]), pct(ci[1]));
            let c = &s.ci95;
            cells.extend([m(s.tl, c.tl), m(s.ne, c.ne), r(s.osr, c.osr), r(s.sr, c.sr), r(s.spl, c.spl), r(s.ndtw, c.ndtw), r(s.sdtw, c.sdtw)]);
        } else {
            cells.extend(std::iter::repeat_n(DASH.to_string(), 7));
        }
        t.push(cells);
    }
    t
}

fn cell(out: &mut String, sort: &str, text: &str) {
    let _ = write!(out, "<td data-v=\"{}\">{}</td>", esc(sort), esc(text));
}

fn episode_rows(view: &RunView, out: &mut String) {
    out.push_str("<table class=\"sortable\" id=\"episodes\"><thead><tr>");
    for h in ["Episode", "Split", "Language", "SR", "SPL", "NE", "nDTW", "Steps", "End"] {
        let _ = write!(out, "<th>{h}</th>");
    }
    out.push_str("</tr></thead><tbody>");
    for (i, r) in view.records.iter().enumerate() {
        let _ = write!(out, "<tr><td data-v=\"{}\"><a href=\"#ep-{i}\">{}</a></td>", esc(&r.episode_id), esc(&r.episode_id));
        cell(out, &format!("{}/{}", r.dataset, r.split), &format!("{} {}", r.dataset, r.split));
        cell(out, &r.language, &r.language);
        match &r.metrics {
            Some(m) => {
                cell(out, &m.sr.to_string(), &format!("{:.0}", m.sr));
                cell(out, &m.spl.to_string(), &format!("{:.3}", m.spl));
                cell(out, &m.ne.to_string(), &format!("{:.2}", m.ne));
                cell(out, &m.ndtw.to_string(), &format!("{:.3}", m.ndtw));
                cell(out, &m.steps.to_string(), &format!("{:.0}", m.steps));
            }
            None => {
                cell(out, "", r.excluded.as_deref().map_or(DASH, |_| "excluded"));
                for _ in 0..4 {
                    cell(out, "", DASH);
                }
            }
        }
        let end = r.end_reason.map(|e| serde_json::to_value(e).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()).unwrap_or_else(|| r.excluded.clone().unwrap_or_default());
        cell(out, &end, &end);
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>");
}

fn outcome(r: &EpisodeRecord) -> String {
    match &r.metrics {
        Some(m) => format!("<span class=\"{}\">{}</span> · SPL {:.2} · NE {:.2} m · nDTW {:.2} · {} steps", if m.sr > 0.5 { "ok" } else { "fail" }, if m.sr > 0.5 { "success" } else { "failure" }, m.spl, m.ne, m.ndtw, m.steps),
        None => format!("excluded: {}", esc(r.excluded.as_deref().unwrap_or(""))),
    }
}

fn legend() -> String {
    let key = |c: plotters::style::RGBColor, what: &str| format!("<span><i style=\"background: rgb({},{},{})\"></i>{what}</span>", c.0, c.1, c.2);
    format!(
        "<p class=\"legend\">{}{}{}{}{}{}{}{}<span><i style=\"background: rgb(236,236,236); border: 1px solid #999\"></i>navigable</span></p>",
        key(plots::REFERENCE, "reference path"),
        key(plots::AGENT, "agent path"),
        key(plots::START, "start"),
        key(plots::GOAL, "goal and its success radius"),
        key(plots::STOP, "stop point"),
        key(plots::COLLISION, "collision"),
        key(plots::VISITED, "visited node (last planning step)"),
        key(plots::GHOST, "ghost node"),
    )
}

/// The per-episode plots; the scenes' map backgrounds go into `styles`, one class per floor.
fn episode_figures(view: &RunView, out: &mut String, styles: &mut String) -> Result<(usize, usize), ReportError> {
    let mut classes: BTreeMap<(String, usize), String> = BTreeMap::new();
    let mut plotted = 0;
    out.push_str("<div class=\"figs\">");
    for (i, r) in view.records.iter().enumerate() {
        let ep = view.episode(&r.key());
        let start = r.trajectory.first().copied().or(ep.map(|e| e.start_position));
        let floor = start.and_then(|p| view.scenes.get(&r.scene_id)?.floor_at(p));
        let _ = write!(out, "<figure class=\"ep\" id=\"ep-{i}\">");
        if let Some((fi, map)) = floor {
            let key = (r.scene_id.clone(), fi);
            let class = match classes.get(&key) {
                Some(c) => c.clone(),
                None => {
                    let c = format!("m{}", classes.len());
                    let png = base64::engine::general_purpose::STANDARD.encode(plots::navmap_png(map)?);
                    let _ = writeln!(styles, ".{c} {{ background-image: url(data:image/png;base64,{png}); }}");
                    classes.insert(key, c.clone());
                    c
                }
            };
            let extent = Extent::of(map);
            let size = extent.pixels(PLOT_WIDTH);
            let plot = EpisodePlot {
                reference: ep.map(|e| e.reference_path.clone()).unwrap_or_default(),
                // a turn leaves the position where it was: one point per place is the same line
                trajectory: { let mut t = r.trajectory.clone(); t.dedup(); t },
                start,
                goal: ep.and_then(|e| e.goal()).map(|g| (g.position, g.radius)),
                collisions: view.forward_step.get(&(r.dataset.clone(), r.split.clone())).map_or_else(Vec::new, |&s| collision_points(r, s)),
                graph: view.graphs[i].clone(),
            };
            let svg = plots::episode_svg(&plot, extent, size)?;
            let _ = write!(out, "<div class=\"map {class}\" style=\"width: {}px; height: {}px\">{svg}</div>", size.0, size.1);
            plotted += 1;
        } else {
            out.push_str("<p class=\"note\">(no map of this scene: its capture is missing)</p>");
        }
        let _ = write!(out, "<figcaption><b>{}</b> · {} {} · {}", esc(&r.episode_id), esc(&r.dataset), esc(&r.split), outcome(r));
        if let Some(e) = ep {
            let text: String = e.instruction.instruction_text.chars().take(400).collect();
            let _ = write!(out, "<br><span class=\"instr\">{}{}</span>", esc(&text), if text.len() < e.instruction.instruction_text.len() { "…" } else { "" });
        }
        out.push_str("</figcaption></figure>");
    }
    out.push_str("</div>");
    Ok((plotted, classes.len()))
}

/// NE histogram (1 m bins, at most 20) and SR by the episodes' geodesic start-goal distance
/// (2 m bins, at most 10).
fn distributions(view: &RunView, out: &mut String) -> Result<(), ReportError> {
    let scored: Vec<&EpisodeRecord> = view.records.iter().filter(|r| r.metrics.is_some()).collect();
    if scored.is_empty() {
        out.push_str("<p class=\"note\">No scored episode yet.</p>");
        return Ok(());
    }
    out.push_str("<div class=\"dist\">");
    let ne: Vec<f64> = scored.iter().filter_map(|r| r.metrics.as_ref().map(|m| m.ne)).filter(|v| v.is_finite()).collect();
    let hi = ne.iter().copied().fold(0.0, f64::max).ceil().max(1.0);
    let width = (hi / 20.0).ceil().max(1.0);
    let n = (hi / width).ceil() as usize;
    let mut counts = vec![0usize; n];
    for v in &ne {
        if let Some(b) = plots::bin_index(*v, 0.0, n as f64 * width, n) {
            counts[b] += 1;
        }
    }
    let bars: Vec<Bar> = counts.iter().enumerate().map(|(b, &c)| Bar { from: b as f64 * width, to: (b + 1) as f64 * width, value: c as f64, label: if c > 0 { c.to_string() } else { String::new() } }).collect();
    out.push_str(&plots::bar_chart_svg("Navigation error", "NE (m)", "episodes", &bars, None, (460, 280))?);
    let by_length: Vec<(f64, bool)> = scored.iter().filter_map(|r| Some((view.episode(&r.key())?.info.geodesic_distance, r.succeeded()?))).filter(|(d, _)| d.is_finite()).collect();
    if !by_length.is_empty() {
        let lo = (by_length.iter().map(|x| x.0).fold(f64::INFINITY, f64::min) / 2.0).floor() * 2.0;
        let top = (by_length.iter().map(|x| x.0).fold(0.0, f64::max) / 2.0).ceil() * 2.0;
        let width = (((top - lo) / 10.0 / 2.0).ceil() * 2.0).max(2.0);
        let n = (((top - lo) / width).ceil() as usize).max(1);
        let mut bins = vec![(0usize, 0usize); n];
        for (d, ok) in &by_length {
            if let Some(b) = plots::bin_index(*d, lo, lo + n as f64 * width, n) {
                bins[b].0 += 1;
                bins[b].1 += usize::from(*ok);
            }
        }
        let bars: Vec<Bar> = bins
            .iter()
            .enumerate()
            .filter(|(_, (total, _))| *total > 0)
            .map(|(b, &(total, ok))| Bar { from: lo + b as f64 * width, to: lo + (b + 1) as f64 * width, value: 100.0 * ok as f64 / total as f64, label: format!("n={total}") })
            .collect();
        out.push_str(&plots::bar_chart_svg("SR by path length", "geodesic start-goal distance (m)", "SR (%)", &bars, Some(105.0), (460, 280))?);
    }
    out.push_str("</div>");
    Ok(())
}

/// The whole page.
pub fn render(view: &RunView, comparison: Option<&RunComparison>) -> Result<(String, ReportStats), ReportError> {
    let m = &view.manifest;
    let agent = m.config.get("agent").and_then(|a| a.get("name")).and_then(|n| n.as_str()).unwrap_or("");
    let mut body = String::new();
    let _ = write!(body, "<h1>{}</h1><p class=\"meta\">agent <b>{}</b> · created {} · config hash <code>{}</code> · vln {} · results format {}</p>", esc(&m.name), esc(agent), esc(&m.created), esc(&m.config_hash[..m.config_hash.len().min(12)]), esc(&m.identity.vln_version), m.format_version);
    if !view.complete() {
        let planned = view.planned.map_or(String::new(), |p| format!(" of {p} planned"));
        let _ = write!(body, "<p class=\"warn\" id=\"incomplete\">This run is incomplete (no summary.json): {} episodes{planned} finished. The tables and plots show those; the summary is made from them.</p>", view.records.len());
    }
    for n in &view.notes {
        let _ = write!(body, "<p class=\"warn\">{}</p>", esc(n));
    }
    if let Some(s) = &view.summary {
        if s.data_sources.iter().any(|d| d.starts_with("vln-synth")) {
            body.push_str("<p class=\"note\">Episodes from vln synth (procedural scenes); not comparable with Matterport3D results.</p>");
        }
    }
    body.push_str("<h2>Summary</h2>");
    body.push_str(&summary_table(view).html());
    if let Some(c) = comparison {
        body.push_str("<h2>Comparison</h2>");
        body.push_str(&super::ablation::comparison_table(c).html());
    }
    body.push_str("<h2>Distributions</h2>");
    distributions(view, &mut body)?;
    body.push_str("<h2>Top-down plots</h2>");
    body.push_str(&legend());
    let mut styles = String::new();
    let (plots, scenes) = episode_figures(view, &mut body, &mut styles)?;
    body.push_str("<h2>Episodes</h2><p class=\"note\">Click a column to sort; an episode's id leads to its plot.</p>");
    episode_rows(view, &mut body);
    let page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>vln report: {}</title><style>{STYLE}{styles}</style></head><body>\n{body}\n<script>{SCRIPT}</script></body></html>\n",
        esc(&m.name)
    );
    Ok((page, ReportStats { episodes: view.records.len(), plots, scenes }))
}

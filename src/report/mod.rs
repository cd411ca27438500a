//! Tables of results in Markdown, CSV, LaTeX and JSON, and a run's HTML report (`vln report`).

pub mod ablation;
pub mod html;
pub mod paper;
pub mod plots;
pub mod run_view;
pub mod table;

pub use table::Table;

use crate::results::{io::write_atomic, ResultsError, RunSummary};
use std::path::Path;

/// The standard VLN-CE result table of a run: one row per split (and language).
pub fn run_table(summary: &RunSummary) -> Table {
    let mut t = Table::new(
        format!("{} ({}, {} convention)", summary.name, summary.agent, summary.convention),
        ["Split", "Episodes", "TL", "NE", "OSR", "SR", "SPL", "nDTW", "sDTW"],
    );
    for row in &summary.rows {
        let s = &row.summary;
        let label = match &row.language {
            Some(l) => format!("{} {} ({l})", row.dataset, row.split),
            None => format!("{} {}", row.dataset, row.split),
        };
        let episodes = if s.excluded_unreachable > 0 { format!("{} (+{} excluded)", s.episodes, s.excluded_unreachable) } else { s.episodes.to_string() };
        let mut cells = vec![label, episodes];
        if s.scored() {
            cells.extend([format!("{:.2}", s.tl), format!("{:.2}", s.ne), pct(s.osr), pct(s.sr), pct(s.spl), pct(s.ndtw), pct(s.sdtw)]);
        } else {
            // No scored episode: a mean of nothing is not 0.
            cells.extend(std::iter::repeat_n(DASH.to_string(), 7));
        }
        t.push(cells);
    }
    let synthetic = summary.data_sources.iter().any(|s| s.starts_with("vln-synth"));
    if synthetic {
        t.note("Episodes from vln synth (procedural scenes); not comparable with Matterport3D results.");
    }
    t
}

/// What a table shows where there is no value.
pub const DASH: &str = "–";

/// Rates as percentages with one decimal, as the VLN-CE papers print them.
pub fn pct(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

/// Write `<stem>.md`, `.csv`, `.tex` and `.json` into a folder, each atomically.
pub fn write_tables(dir: &Path, stem: &str, t: &Table) -> Result<(), ResultsError> {
    write_atomic(&dir.join(format!("{stem}.md")), t.markdown().as_bytes())?;
    write_atomic(&dir.join(format!("{stem}.csv")), t.csv().as_bytes())?;
    write_atomic(&dir.join(format!("{stem}.tex")), t.latex().as_bytes())?;
    write_atomic(&dir.join(format!("{stem}.json")), t.json().as_bytes())
}

/// Write a run's table.{md,csv,tex,json} into its folder.
pub fn write_run_tables(dir: &Path, summary: &RunSummary) -> Result<(), ResultsError> {
    write_tables(dir, "table", &run_table(summary))
}

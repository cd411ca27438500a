//! The papers' reported numbers (`results/reference/*.json`) and tables that lay a run or an
//! ablation beside them: reported, this run, difference, with what data and models the run used.
//!
//! Reported values stay in the papers' units (percent for rates, metres for TL/NE); a run's
//! fractions are converted to percent before they are compared.

use super::Table;
use crate::results::{ModelInfo, RunSummary};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const SCHEMA: &str = "vln-reference/1";

#[derive(Debug, thiserror::Error)]
pub enum PaperError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: schema `{found}`, expected `{SCHEMA}`")]
    Schema { path: PathBuf, found: String },
    #[error("no reference paper `{name}` (known: {known})")]
    NoPaper { name: String, known: String },
    #[error("{paper} has no table `{number}` (tables: {known})")]
    NoTable { paper: String, number: String, known: String },
    #[error("{0}")]
    NoMatch(String),
}

/// One paper's file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferencePaper {
    pub schema: String,
    pub paper: PaperInfo,
    pub tables: Vec<PaperTable>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperInfo {
    /// The seed's number ("000").
    pub id: String,
    /// The seed file the numbers were read from.
    pub seed: String,
    pub name: String,
    pub title: String,
    /// The `vln` agent that implements it.
    pub pipeline: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TableKind {
    /// The paper's method against earlier methods.
    Comparison,
    /// Variants of the paper's own method.
    Ablation,
    /// Anything else with numbers (graph statistics, timings).
    Other,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperTable {
    /// `<paper>/<number>`, e.g. "fild-nav/2".
    pub id: String,
    /// As printed: "1", "II".
    pub number: String,
    pub kind: TableKind,
    pub caption: String,
    /// vln's dataset name of the episodes ("r2r-ce"); null where no dataset applies.
    pub dataset: Option<String>,
    /// Non-metric columns: ablation check marks and settings.
    #[serde(default)]
    pub columns: Vec<SettingColumn>,
    pub splits: Vec<SplitSpec>,
    pub rows: Vec<PaperRow>,
    #[serde(default)]
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SettingColumn {
    pub key: String,
    pub label: String,
    pub kind: ColumnKind,
    /// The agent option (dotted, under `[agent]`) the column shows for a run: a check column is
    /// ticked when the option equals `when` (default true), a text column prints its value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub option: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub when: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColumnKind {
    Check,
    Text,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitSpec {
    /// vln's split name ("val_unseen", "test"), or "all".
    pub split: String,
    /// The paper's header over the split.
    pub label: String,
    /// Metric keys in the paper's column order (see README.md for units).
    pub metrics: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Setting {
    Check(bool),
    Text(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperRow {
    pub method: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cite: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<String>,
    /// The paper's own method or the configuration it adopts.
    #[serde(default)]
    pub ours: bool,
    /// Values of the table's `columns`, by key.
    #[serde(default)]
    pub settings: BTreeMap<String, Setting>,
    /// The `vln` agent options this row corresponds to (dotted keys under `[agent]`).
    #[serde(default)]
    pub options: BTreeMap<String, serde_json::Value>,
    /// split -> metric -> value; null where the paper prints a dash or nothing.
    pub values: BTreeMap<String, BTreeMap<String, Option<f64>>>,
    /// "split/metric" -> why the value is doubtful or missing.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub uncertain: BTreeMap<String, String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl PaperRow {
    pub fn value(&self, split: &str, metric: &str) -> Option<f64> {
        self.values.get(split).and_then(|m| m.get(metric)).copied().flatten()
    }
}

/// The default directory of the reference files.
pub fn default_dir() -> PathBuf {
    PathBuf::from("results/reference")
}

pub fn load_file(path: &Path) -> Result<ReferencePaper, PaperError> {
    let text = std::fs::read_to_string(path).map_err(|source| PaperError::Io { path: path.to_path_buf(), source })?;
    let p: ReferencePaper = serde_json::from_str(&text).map_err(|e| PaperError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
    if p.schema != SCHEMA {
        return Err(PaperError::Schema { path: path.to_path_buf(), found: p.schema });
    }
    Ok(p)
}

/// Every `*.json` of a directory, in file-name order.
pub fn load_dir(dir: &Path) -> Result<Vec<ReferencePaper>, PaperError> {
    let rd = std::fs::read_dir(dir).map_err(|source| PaperError::Io { path: dir.to_path_buf(), source })?;
    let mut paths: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    paths.sort();
    paths.iter().map(|p| load_file(p)).collect()
}

/// A paper by seed id, name or pipeline, case-insensitively ("000", "FILD-Nav", "fild-nav").
pub fn find_paper<'a>(papers: &'a [ReferencePaper], name: &str) -> Result<&'a ReferencePaper, PaperError> {
    let n = name.to_ascii_lowercase();
    papers
        .iter()
        .find(|p| p.paper.id == n || p.paper.name.to_ascii_lowercase() == n || p.paper.pipeline == n)
        .ok_or_else(|| PaperError::NoPaper { name: name.into(), known: papers.iter().map(|p| p.paper.pipeline.as_str()).collect::<Vec<_>>().join(", ") })
}

/// A table by its printed number; arabic and roman numerals are interchangeable ("2" = "II").
pub fn find_table<'a>(paper: &'a ReferencePaper, number: &str) -> Result<&'a PaperTable, PaperError> {
    let want = table_ordinal(number);
    paper
        .tables
        .iter()
        .find(|t| t.number.eq_ignore_ascii_case(number.trim()) || (want.is_some() && table_ordinal(&t.number) == want))
        .ok_or_else(|| PaperError::NoTable {
            paper: paper.paper.name.clone(),
            number: number.into(),
            known: paper.tables.iter().map(|t| t.number.as_str()).collect::<Vec<_>>().join(", "),
        })
}

fn table_ordinal(s: &str) -> Option<u32> {
    let s = s.trim().trim_start_matches(|c: char| c.eq_ignore_ascii_case(&'t') || c == ' ');
    if let Ok(n) = s.parse() {
        return Some(n);
    }
    let digit = |c: char| match c.to_ascii_uppercase() {
        'I' => Some(1),
        'V' => Some(5),
        'X' => Some(10),
        'L' => Some(50),
        _ => None,
    };
    let ds: Option<Vec<u32>> = s.chars().map(digit).collect();
    let ds = ds.filter(|d| !d.is_empty())?;
    let mut total = 0i64;
    for (i, d) in ds.iter().enumerate() {
        if ds.get(i + 1).is_some_and(|n| n > d) {
            total -= i64::from(*d);
        } else {
            total += i64::from(*d);
        }
    }
    u32::try_from(total).ok()
}

/// The paper a run's agent implements, if any.
pub fn paper_for_agent<'a>(papers: &'a [ReferencePaper], agent: &str) -> Option<&'a ReferencePaper> {
    papers.iter().find(|p| p.paper.pipeline == agent)
}

/// The first comparison table whose dataset the run has rows for.
pub fn comparison_table_for<'a>(paper: &'a ReferencePaper, summary: &RunSummary) -> Option<&'a PaperTable> {
    let datasets: Vec<&str> = summary.rows.iter().map(|r| r.dataset.as_str()).collect();
    let comparisons = || paper.tables.iter().filter(|t| t.kind == TableKind::Comparison && !t.rows.is_empty());
    comparisons().find(|t| t.dataset.as_deref().is_some_and(|d| datasets.contains(&d))).or_else(|| comparisons().next())
}

// ---------------------------------------------------------------------------------------------
// Metrics: labels and a run's values in the papers' units.

/// The column label of a metric key.
pub fn metric_label(key: &str) -> &str {
    match key {
        "delta" => "|Δ|",
        "open" => "%Open",
        "nodes_total" => "Nodes",
        "edges_per_scene" => "Edges/scene",
        "nodes_per_scene" => "Nodes/scene",
        "edge_length" => "Edge length",
        "edges_per_node" => "Edges/node",
        "backbone_ms" => "Backbone (ms)",
        "waypoint_ms" => "Waypoint (ms)",
        "view_ms" => "View (ms)",
        "planner_ms" => "Planner (ms)",
        "total_ms" => "Total (ms)",
        "steps" => "Steps",
        k => k,
    }
}

/// A run's value of a metric for a split of a dataset, in the paper's units; None when the
/// run has no such split or `vln eval` does not measure that metric.
pub fn run_value(summary: &RunSummary, dataset: Option<&str>, split: &str, metric: &str) -> Option<f64> {
    if !matches!(metric, "TL" | "NE" | "OSR" | "SR" | "SPL" | "nDTW" | "sDTW" | "steps") {
        return agent_metric(summary, metric);
    }
    let row = summary.rows.iter().find(|r| r.language.is_none() && r.split == split && dataset.is_none_or(|d| r.dataset == d))?;
    let s = &row.summary;
    if !s.scored() {
        return None;
    }
    Some(match metric {
        "TL" => s.tl,
        "NE" => s.ne,
        "OSR" => 100.0 * s.osr,
        "SR" => 100.0 * s.sr,
        "SPL" => 100.0 * s.spl,
        "nDTW" => 100.0 * s.ndtw,
        "sDTW" => 100.0 * s.sdtw,
        "steps" => s.steps,
        _ => return None,
    })
}

/// A run-wide figure the agent itself reports for a paper table (SMART's graph statistics),
/// under `agent_stats.paper_metrics`; such tables have the one split "all".
pub fn agent_metric(summary: &RunSummary, metric: &str) -> Option<f64> {
    summary.agent_stats.get("paper_metrics")?.get(metric)?.as_f64()
}

/// Rates with one decimal, distances with two; a reported value as the shortest decimal.
fn fmt_run(metric: &str, v: Option<f64>) -> String {
    match v {
        None => "–".into(),
        Some(v) if matches!(metric, "TL" | "NE" | "edge_length" | "edges_per_node") => format!("{v:.2}"),
        Some(v) if metric == "nodes_total" => format!("{v:.0}"),
        Some(v) => format!("{v:.1}"),
    }
}

/// Distances with two decimals as the papers mostly print them; other values as the shortest
/// decimal (rates are printed with 0-2 decimals, and JSON keeps no trailing zeros).
fn fmt_reported(metric: &str, v: Option<f64>) -> String {
    match v {
        None => "–".into(),
        Some(v) if matches!(metric, "TL" | "NE") => format!("{v:.2}"),
        Some(v) => format!("{v}"),
    }
}

fn fmt_diff(metric: &str, run: Option<f64>, reported: Option<f64>) -> String {
    match (run, reported) {
        (Some(a), Some(b)) if matches!(metric, "TL" | "NE") => format!("{:+.2}", a - b),
        (Some(a), Some(b)) => format!("{:+.1}", a - b),
        _ => "–".into(),
    }
}

// ---------------------------------------------------------------------------------------------
// What a run used.

/// The data and models behind a run, as a table note says them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub agent: String,
    pub data_sources: Vec<String>,
    /// The model files the run loaded, each with the `vln.size` its builder wrote into it.
    pub models: Vec<ModelInfo>,
    /// The run's `[agent]` options without `name`, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent_options: Option<toml::Table>,
}

/// What a model's `vln.size` says about its weights.
fn describe_size(size: &str) -> &'static str {
    match size {
        "tiny" => "tiny architectures, seeded random weights",
        "reference" => "full-size architectures, seeded random weights",
        "synthetic" => "hand-set stand-ins for the synthetic world",
        "trained" => "trained here on synthetic episodes",
        "checkpoint" => "exported from a checkpoint",
        "" => "no vln.size metadata: of unknown origin",
        _ => "unknown vln.size",
    }
}

impl Provenance {
    /// From a summary (which lists the models the run loaded) and, when known, the run's
    /// `[agent]` options.
    pub fn new(summary: &RunSummary, agent_options: Option<&toml::Table>) -> Self {
        let mut data_sources = summary.data_sources.clone();
        data_sources.dedup();
        Self { agent: summary.agent.clone(), data_sources, models: summary.models.clone(), agent_options: agent_options.cloned() }
    }

    pub fn synthetic_data(&self) -> bool {
        self.data_sources.iter().any(|s| s.starts_with("vln-synth"))
    }

    /// Models whose own metadata says they carry no released weights: built by
    /// `scripts/build_models.py` (tiny, reference, synthetic) or trained here on synthetic
    /// episodes. Read from each file's `vln.size`, not from its folder's name.
    pub fn stand_in_models(&self) -> bool {
        self.models.iter().any(|m| matches!(m.size.as_str(), "tiny" | "reference" | "synthetic" | "trained"))
    }

    pub fn reference_agent(&self) -> bool {
        matches!(self.agent.as_str(), "oracle" | "random" | "forward")
    }

    /// Whether the run could stand for the paper's numbers at all.
    pub fn is_reproduction(&self) -> bool {
        !self.synthetic_data() && !self.stand_in_models() && !self.reference_agent()
    }

    /// The notes a table carries: data, models, and whether it is a reproduction.
    pub fn notes(&self) -> Vec<String> {
        let mut notes = Vec::new();
        let data = if self.data_sources.is_empty() { "unknown".to_string() } else { self.data_sources.join("; ") };
        if self.synthetic_data() {
            notes.push(format!("Data: synthetic episodes from vln synth (procedural scenes, not Matterport3D): {data}."));
        } else {
            notes.push(format!("Data: {data}."));
        }
        let models = if self.reference_agent() {
            format!("Agent: the `{}` reference agent, which uses no learned models.", self.agent)
        } else if self.models.is_empty() {
            format!("Agent: `{}`; it loaded no models.", self.agent)
        } else {
            // One phrase per folder and size: "models/synthetic (hand-set stand-ins ...)".
            let mut groups: Vec<(String, &str, usize)> = Vec::new();
            for m in &self.models {
                let dir = Path::new(&m.path).parent().map(|p| p.display().to_string()).unwrap_or_default();
                match groups.iter_mut().find(|(d, s, _)| *d == dir && *s == m.size.as_str()) {
                    Some(g) => g.2 += 1,
                    None => groups.push((dir, m.size.as_str(), 1)),
                }
            }
            let described: Vec<String> = groups.iter().map(|(d, s, n)| format!("{d} ({n} files; {})", describe_size(s))).collect();
            format!("Agent: `{}` with models {}.", self.agent, described.join(", "))
        };
        notes.push(models);
        if self.is_reproduction() {
            notes.push("The reported numbers are the paper's; compare only where the data and checkpoints are the paper's.".into());
        } else {
            let mut why = Vec::new();
            if self.synthetic_data() {
                why.push("synthetic episodes");
            }
            if self.stand_in_models() {
                why.push("models without the paper's released weights");
            }
            if self.reference_agent() {
                why.push("a reference agent");
            }
            notes.push(format!(
                "NOT A REPRODUCTION: this run used {}; its numbers check the pipeline, they say nothing about the paper's results, and the differences are not errors of the paper.",
                why.join(" and ")
            ));
        }
        notes
    }
}

// ---------------------------------------------------------------------------------------------
// Tables.

fn header(table: &PaperTable, first: &str) -> Vec<String> {
    let mut cols = vec![first.to_string()];
    cols.extend(table.columns.iter().map(|c| c.label.clone()));
    let many = table.splits.len() > 1;
    for s in &table.splits {
        for m in &s.metrics {
            cols.push(if many { format!("{} {}", s.label, metric_label(m)) } else { metric_label(m).to_string() });
        }
    }
    cols
}

fn setting_cells(table: &PaperTable, settings: &BTreeMap<String, Setting>) -> Vec<String> {
    table
        .columns
        .iter()
        .map(|c| match settings.get(&c.key) {
            Some(Setting::Check(true)) => "✓".into(),
            Some(Setting::Check(false)) | None => String::new(),
            Some(Setting::Text(s)) => s.clone(),
        })
        .collect()
}

/// A run's cells under the setting columns, from its agent options where a column names one.
fn run_setting_cells(table: &PaperTable, options: Option<&toml::Table>) -> Vec<String> {
    table
        .columns
        .iter()
        .map(|c| {
            let Some(v) = c.option.as_deref().zip(options).and_then(|(k, o)| lookup(o, k)) else { return String::new() };
            match c.kind {
                ColumnKind::Check => {
                    let want = c.when.clone().unwrap_or(serde_json::Value::Bool(true));
                    if same_value(v, &want) { "✓".into() } else { String::new() }
                }
                ColumnKind::Text => v.as_str().map_or_else(|| v.to_string(), str::to_string),
            }
        })
        .collect()
}

fn row_label(r: &PaperRow) -> String {
    match &r.cite {
        Some(c) => format!("{} {c}", r.method),
        None => r.method.clone(),
    }
}

fn reported_cells(table: &PaperTable, r: &PaperRow) -> Vec<String> {
    table.splits.iter().flat_map(|s| s.metrics.iter().map(|m| fmt_reported(m, r.value(&s.split, m)))).collect()
}

fn run_cells(table: &PaperTable, summary: &RunSummary) -> Vec<String> {
    let ds = table.dataset.as_deref();
    table.splits.iter().flat_map(|s| s.metrics.iter().map(move |m| fmt_run(m, run_value(summary, ds, &s.split, m)))).collect()
}

fn diff_cells(table: &PaperTable, summary: &RunSummary, r: &PaperRow) -> Vec<String> {
    let ds = table.dataset.as_deref();
    table.splits.iter().flat_map(|s| s.metrics.iter().map(move |m| fmt_diff(m, run_value(summary, ds, &s.split, m), r.value(&s.split, m)))).collect()
}

fn title(paper: &PaperInfo, table: &PaperTable) -> String {
    format!("{} Table {}: {}", paper.name, table.number, table.caption)
}

/// Notes common to every table beside a paper: the splits the run lacks, the table's own notes.
fn coverage_notes(table: &PaperTable, summaries: &[&RunSummary]) -> Vec<String> {
    let mut notes = Vec::new();
    let ds = table.dataset.as_deref();
    for s in &table.splits {
        if s.split != "all" && !summaries.iter().any(|r| s.metrics.iter().any(|m| run_value(r, ds, &s.split, m).is_some())) {
            notes.push(format!("The run has no {} {} results; its cells are dashes.", ds.unwrap_or(""), s.split).replace("  ", " "));
        }
    }
    let measured = ["TL", "NE", "OSR", "SR", "SPL", "nDTW", "sDTW", "steps"];
    let unmeasured: Vec<&str> =
        table.splits.iter().flat_map(|s| s.metrics.iter()).map(|m| m.as_str()).filter(|m| !measured.contains(m) && !summaries.iter().any(|r| agent_metric(r, m).is_some())).collect();
    if !unmeasured.is_empty() {
        notes.push(format!("`vln eval` does not measure {}; those cells are dashes.", unmeasured.join(", ")));
    }
    // What the agent itself says its figures mean (SMART: navigation steps only).
    for r in summaries {
        for n in r.agent_stats.get("table_notes").and_then(|v| v.as_array()).into_iter().flatten().filter_map(|v| v.as_str()) {
            if !notes.iter().any(|m| m == n) {
                notes.push(n.to_string());
            }
        }
    }
    notes.push("Reported: the paper's numbers (rates in %, TL and NE in m). Difference: this run minus the reported row.".into());
    notes.extend(table.notes.iter().map(|n| format!("Paper table: {n}")));
    notes
}

/// A comparison table beside one run: every reported row, then the run and its difference from
/// `against` (a row's method name; default the paper's own row).
pub fn beside_run(paper: &PaperInfo, table: &PaperTable, summary: &RunSummary, provenance: &Provenance, against: Option<&str>) -> Result<Table, PaperError> {
    let base = match against {
        Some(name) => table.rows.iter().find(|r| r.method.eq_ignore_ascii_case(name)).ok_or_else(|| {
            PaperError::NoMatch(format!("{} has no row `{name}` (rows: {})", table.id, table.rows.iter().map(|r| r.method.as_str()).collect::<Vec<_>>().join(", ")))
        })?,
        None => table.rows.iter().rev().find(|r| r.ours).or(table.rows.last()).ok_or_else(|| PaperError::NoMatch(format!("{} has no rows in the reference data", table.id)))?,
    };
    let mut t = Table::new(title(paper, table), header(table, "Method"));
    for r in &table.rows {
        let mut cells = vec![format!("reported: {}", row_label(r))];
        cells.extend(setting_cells(table, &r.settings));
        cells.extend(reported_cells(table, r));
        t.push(cells);
    }
    let blank = vec![String::new(); table.columns.len()];
    let mut cells = vec![format!("this run: {} ({})", summary.name, summary.agent)];
    cells.extend(run_setting_cells(table, provenance.agent_options.as_ref()));
    cells.extend(run_cells(table, summary));
    t.push(cells);
    let mut cells = vec![format!("difference vs {}", base.method)];
    cells.extend(blank);
    cells.extend(diff_cells(table, summary, base));
    t.push(cells);
    for n in provenance.notes() {
        t.note(n);
    }
    for n in coverage_notes(table, &[summary]) {
        t.note(n);
    }
    Ok(t)
}

/// One variant of an ablation as the paper table sees it.
pub struct VariantRun<'a> {
    pub name: &'a str,
    /// The variant's effective agent options (base config plus overrides).
    pub agent_options: &'a toml::Table,
    /// An explicit paper row (method name or 1-based index) from the ablation config.
    pub row: Option<&'a str>,
    pub summary: &'a RunSummary,
}

/// The paper row a variant stands for: the one named, else the one whose `options` all equal
/// the variant's agent options.
pub fn match_row(table: &PaperTable, v: &VariantRun) -> Option<usize> {
    if let Some(r) = v.row {
        if let Ok(i) = r.parse::<usize>() {
            return (i >= 1 && i <= table.rows.len()).then(|| i - 1);
        }
        return table.rows.iter().position(|row| row.method.eq_ignore_ascii_case(r));
    }
    table.rows.iter().position(|row| !row.options.is_empty() && row.options.iter().all(|(k, want)| lookup(v.agent_options, k).is_some_and(|have| same_value(have, want))))
}

/// The value at a dotted key ("landmarks.waypoint") of an options table.
pub(crate) fn lookup<'a>(t: &'a toml::Table, dotted: &str) -> Option<&'a toml::Value> {
    let mut parts = dotted.split('.');
    let mut cur = t.get(parts.next()?)?;
    for p in parts {
        cur = cur.as_table()?.get(p)?;
    }
    Some(cur)
}

fn same_value(a: &toml::Value, b: &serde_json::Value) -> bool {
    match (a, b) {
        (toml::Value::Boolean(x), serde_json::Value::Bool(y)) => x == y,
        (toml::Value::String(x), serde_json::Value::String(y)) => x == y,
        (toml::Value::Integer(x), serde_json::Value::Number(y)) => y.as_f64() == Some(*x as f64),
        (toml::Value::Float(x), serde_json::Value::Number(y)) => y.as_f64() == Some(*x),
        _ => false,
    }
}

/// An ablation table beside the paper's: for each paper row, the reported numbers, the variant
/// that stands for it and their difference; variants without a paper row come last.
pub fn beside_ablation(paper: &PaperInfo, table: &PaperTable, variants: &[VariantRun], provenance: &Provenance) -> Table {
    let mut t = Table::new(title(paper, table), header(table, "Row"));
    let matched: Vec<Option<usize>> = variants.iter().map(|v| match_row(table, v)).collect();
    let blank = vec![String::new(); table.columns.len()];
    for (i, r) in table.rows.iter().enumerate() {
        let mut cells = vec![format!("reported: {}", row_label(r))];
        cells.extend(setting_cells(table, &r.settings));
        cells.extend(reported_cells(table, r));
        t.push(cells);
        for (v, _) in variants.iter().zip(&matched).filter(|(_, m)| **m == Some(i)) {
            let mut cells = vec![format!("this run: {}", v.name)];
            cells.extend(run_setting_cells(table, Some(v.agent_options)));
            cells.extend(run_cells(table, v.summary));
            t.push(cells);
            let mut cells = vec!["difference".to_string()];
            cells.extend(blank.clone());
            cells.extend(diff_cells(table, v.summary, r));
            t.push(cells);
        }
    }
    let unmatched: Vec<&str> = variants.iter().zip(&matched).filter(|(_, m)| m.is_none()).map(|(v, _)| v.name).collect();
    for (v, _) in variants.iter().zip(&matched).filter(|(_, m)| m.is_none()) {
        let mut cells = vec![format!("this run: {} (no paper row)", v.name)];
        cells.extend(run_setting_cells(table, Some(v.agent_options)));
        cells.extend(run_cells(table, v.summary));
        t.push(cells);
    }
    for n in provenance.notes() {
        t.note(n);
    }
    if !unmatched.is_empty() {
        t.note(format!("Variants matching no paper row (by its options or an explicit `row`): {}.", unmatched.join(", ")));
    }
    let summaries: Vec<&RunSummary> = variants.iter().map(|v| v.summary).collect();
    for n in coverage_notes(table, &summaries) {
        t.note(n);
    }
    t
}

/// A paper table alone, as reported.
pub fn reported_table(paper: &PaperInfo, table: &PaperTable) -> Table {
    let mut t = Table::new(title(paper, table), header(table, "Method"));
    for r in &table.rows {
        let mut cells = vec![row_label(r)];
        cells.extend(setting_cells(table, &r.settings));
        cells.extend(reported_cells(table, r));
        t.push(cells);
    }
    if table.rows.is_empty() {
        t.note("No numbers recorded for this table (see the notes).");
    }
    for n in &table.notes {
        t.note(n.clone());
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Summary;
    use crate::results::{FormatVersion, SummaryRow};

    fn reference() -> Vec<ReferencePaper> {
        load_dir(&Path::new(env!("CARGO_MANIFEST_DIR")).join("results/reference")).expect("reference files load")
    }

    fn model(path: &str, size: &str) -> ModelInfo {
        ModelInfo { path: path.into(), sha256: String::new(), contract: "planner".into(), size: size.into(), variant: "default".into() }
    }

    fn summary(sources: &[&str], agent: &str, sr: f64) -> RunSummary {
        summary_with(sources, agent, sr, vec![])
    }

    fn summary_with(sources: &[&str], agent: &str, sr: f64, models: Vec<ModelInfo>) -> RunSummary {
        let mut s: Summary = crate::metrics::aggregate(&[], 0, 0);
        (s.episodes, s.tl, s.ne, s.osr, s.spl, s.ndtw, s.sdtw) = (10, 10.0, 4.0, 0.7, 0.5, 0.6, 0.4);
        s.sr = sr;
        RunSummary {
            format_version: FormatVersion::CURRENT,
            config_hash: "h".into(),
            models,
            runtime: None,
            episodes_total: 10,
            name: "t".into(),
            agent: agent.into(),
            convention: "vlnce".into(),
            seed: 0,
            threads: 1,
            episodes_files: vec![],
            data_sources: sources.iter().map(|s| s.to_string()).collect(),
            rows: vec![SummaryRow { dataset: "r2r-ce".into(), split: "val_unseen".into(), language: None, summary: s }],
            episodes_run: 10,
            wall_seconds: 1.0,
            episodes_per_second: 10.0,
            agent_stats: serde_json::Value::Null,
            vln_version: "0".into(),
            shard: None,
            merged_from: vec![],
        }
    }

    fn row_of(t: &Table, label: &str) -> Vec<String> {
        t.rows.iter().find(|r| r[0] == label).cloned().unwrap_or_default()
    }

    #[test]
    fn finds_papers_and_tables_by_any_name_and_numeral() {
        let r = reference();
        let p = find_paper(&r, "FILD-Nav").unwrap();
        assert_eq!(p.paper.id, "000");
        assert_eq!(find_paper(&r, "001").unwrap().paper.pipeline, "mv-topo");
        assert_eq!(find_table(p, "II").unwrap().number, "2");
        let mv = find_paper(&r, "mv-topo").unwrap();
        assert_eq!(find_table(mv, "2").unwrap().number, "II");
        assert_eq!(find_table(find_paper(&r, "ovl-map").unwrap(), "4").unwrap().number, "IV");
        assert!(find_table(p, "9").unwrap_err().to_string().contains("1, 2, 3"));
        assert!(find_paper(&r, "nope").is_err());
        assert_eq!(table_ordinal("XIV"), Some(14));
    }

    #[test]
    fn run_values_are_in_percent_and_match_the_dataset() {
        let s = summary(&["vln-synth seed 1"], "random", 0.25);
        assert_eq!(run_value(&s, Some("r2r-ce"), "val_unseen", "SR"), Some(25.0));
        assert_eq!(run_value(&s, Some("r2r-ce"), "val_unseen", "TL"), Some(10.0));
        assert_eq!(run_value(&s, Some("rxr-ce"), "val_unseen", "SR"), None);
        assert_eq!(run_value(&s, Some("r2r-ce"), "val_seen", "SR"), None);
        assert_eq!(run_value(&s, Some("r2r-ce"), "val_unseen", "d_C"), None);
    }

    #[test]
    fn synthetic_runs_say_they_are_not_reproductions() {
        let s = summary_with(&["vln-synth seed 1"], "fild-nav", 0.5, vec![model("models/synthetic/planner.onnx", "synthetic")]);
        let p = Provenance::new(&s, None);
        assert!(p.synthetic_data() && p.stand_in_models() && !p.is_reproduction());
        let notes = p.notes().join("\n");
        assert!(notes.contains("NOT A REPRODUCTION") && notes.contains("synthetic episodes") && notes.contains("models/synthetic (1 files; hand-set"), "{notes}");
        // Real data and exported checkpoints: no such warning.
        let s = summary_with(&["habitat R2R-CE v1"], "fild-nav", 0.5, vec![model("checkpoints/fild/planner.onnx", "checkpoint")]);
        let p = Provenance::new(&s, None);
        assert!(p.is_reproduction(), "{:?}", p.notes());
        assert!(!p.notes().join(" ").contains("NOT A REPRODUCTION"));
    }

    #[test]
    fn a_renamed_copy_of_the_stand_ins_is_still_a_stand_in() {
        // The folder's name says nothing; the files' own vln.size does.
        let s = summary_with(&["habitat R2R-CE v1"], "fild-nav", 0.5, vec![model("checkpoints/released/planner.onnx", "tiny")]);
        let p = Provenance::new(&s, None);
        assert!(p.stand_in_models() && !p.is_reproduction());
        assert!(p.notes().join(" ").contains("checkpoints/released (1 files; tiny architectures"), "{:?}", p.notes());
        let trained = summary_with(&["habitat R2R-CE v1"], "etpnav", 0.5, vec![model("models/trained/planner.onnx", "trained")]);
        assert!(!Provenance::new(&trained, None).is_reproduction());
    }

    #[test]
    fn a_split_without_scored_episodes_has_no_values() {
        let mut s = summary(&["vln-synth seed 1"], "random", 0.25);
        s.rows[0].summary.episodes = 0;
        assert_eq!(run_value(&s, Some("r2r-ce"), "val_unseen", "SR"), None);
        let t = crate::report::run_table(&s);
        assert_eq!(t.rows[0][2..], ["–", "–", "–", "–", "–", "–", "–"]);
    }

    #[test]
    fn run_beside_fild_table_1_reports_every_row_and_the_difference() {
        let r = reference();
        let p = find_paper(&r, "fild-nav").unwrap();
        let table = find_table(p, "1").unwrap();
        let s = summary(&["vln-synth seed 1"], "random", 0.5);
        let t = beside_run(&p.paper, table, &s, &Provenance::new(&s, None), None).unwrap();
        assert_eq!(t.rows.len(), table.rows.len() + 2);
        assert_eq!(t.columns.len(), 1 + 15);
        let diff = t.rows.last().unwrap();
        assert_eq!(diff[0], "difference vs FILD-Nav");
        // Val Unseen SR is column 1 + 5 + 3: the run's 50.0 against the reported 59.
        assert_eq!(t.columns[9], "Val Unseen SR");
        assert_eq!(diff[9], "-9.0");
        assert_eq!(diff[1], "–", "the run has no val_seen");
        let md = t.markdown();
        assert!(md.contains("NOT A REPRODUCTION") && md.contains("reported: ETPNav An et al., 2024"), "{md}");
        assert!(t.latex().contains("\\caption{FILD-Nav Table 1"));
        let e = beside_run(&p.paper, table, &s, &Provenance::new(&s, None), Some("Nope")).unwrap_err().to_string();
        assert!(e.contains("Nope") && e.contains("ETPNav"), "{e}");
    }

    #[test]
    fn ablation_variants_match_paper_rows_by_options_or_by_name() {
        let r = reference();
        let p = find_paper(&r, "fild-nav").unwrap();
        let table = find_table(p, "2").unwrap();
        let s = summary(&["vln-synth seed 1"], "fild-nav", 0.5);
        let none: toml::Table = toml::from_str("[landmarks]\nwaypoint = false\nnode = false").unwrap();
        let both: toml::Table = toml::from_str("[landmarks]\nwaypoint = true\nnode = true").unwrap();
        let other: toml::Table = toml::from_str("x = 1").unwrap();
        let vs = [
            VariantRun { name: "none", agent_options: &none, row: None, summary: &s },
            VariantRun { name: "both", agent_options: &both, row: None, summary: &s },
            VariantRun { name: "named", agent_options: &other, row: Some("2"), summary: &s },
            VariantRun { name: "stray", agent_options: &other, row: None, summary: &s },
        ];
        assert_eq!(vs.iter().map(|v| match_row(table, v)).collect::<Vec<_>>(), vec![Some(0), Some(3), Some(1), None]);
        let t = beside_ablation(&p.paper, table, &vs, &Provenance::new(&s, None));
        let labels: Vec<&str> = t.rows.iter().map(|r| r[0].as_str()).collect();
        assert_eq!(labels[0], "reported: no landmarks");
        assert_eq!(labels[1], "this run: none");
        assert_eq!(labels[2], "difference");
        assert!(labels.last().unwrap().contains("stray (no paper row)"));
        assert_eq!(&t.columns[1..3], ["Waypoint", "Node"]);
        // A run's check marks come from its own options, not from the paper row's.
        let row = |label: &str| t.rows.iter().find(|r| r[0] == label).unwrap().clone();
        assert_eq!(row("this run: none")[1..3], ["", ""]);
        assert_eq!(row("this run: both")[1..3], ["✓", "✓"]);
        let mv = find_paper(&r, "mv-topo").unwrap();
        let fusion = find_table(mv, "II").unwrap();
        let early: toml::Table = toml::from_str("fusion = \"early\"").unwrap();
        let t = beside_ablation(&mv.paper, fusion, &[VariantRun { name: "early", agent_options: &early, row: None, summary: &s }], &Provenance::new(&s, None));
        assert_eq!(row_of(&t, "this run: early")[1..4], ["", "✓", ""]);
        assert_eq!(t.rows.iter().position(|r| r[0] == "this run: early"), Some(2), "after the early-fusion row");
    }
}

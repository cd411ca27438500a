//! `vln fidelity`: the error of lattice replay itself. One agent with its models runs the same
//! episodes with exact observations (rendered at the true pose) and with captures at several
//! lattice spacings; every lattice run is paired with the exact one: per split the metrics,
//! their paired differences with bootstrap intervals, the episodes whose success flipped, the
//! snap distances, and each spacing's capture size and eval speed (docs/fidelity.md).
//!
//! The runs are an ablation whose first variant is the exact run, so its tables and
//! `ablation.json` come with it; `fidelity.{json,md,svg}` add what is particular to fidelity.

use super::ablate::{apply_override, flatten_overrides, run_ablation, AblateError, AblateOptions, AblationConfig, AblationOutput, Base, VariantConfig};
use super::compare::{compare_runs, CompareError};
use super::config::{ConfigError, EvalConfig};
use super::progress::Reporter;
use crate::format::capture::SceneCapture;
use crate::format::episodes::EpisodeSet;
use crate::format::validate::capture_for;
use crate::format::FormatError;
use crate::metrics::PairedDifference;
use crate::results::{self, io, FormatVersion, ResultsError, SummaryRow};
use crate::synth::dataset::{build_scene, write_capture, SynthError};
use crate::synth::plan::{PlanError, SynthPlan};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

pub const FIDELITY_FILE: &str = "fidelity.json";

#[derive(Debug, thiserror::Error)]
pub enum FidelityError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, #[source] source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: {reason}", path.display())]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Synth(#[from] SynthError),
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error(transparent)]
    Ablate(#[from] AblateError),
    #[error(transparent)]
    Compare(#[from] CompareError),
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error(transparent)]
    Plot(#[from] crate::report::plots::PlotError),
}

/// The fidelity config (TOML). Unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FidelityConfig {
    pub name: String,
    /// The eval config whose agent and models are measured.
    pub base: PathBuf,
    /// The synth plan that generated the base config's captures.
    pub plan: PathBuf,
    /// Lattice spacings to capture and run, metres.
    pub spacings: Vec<f64>,
    /// The spacing the goal is judged at (default: the plan's, the bundled captures').
    #[serde(default)]
    pub default_spacing: Option<f64>,
    /// Where the captures of each spacing are kept (`<dir>/<spacing>/`), built when missing.
    #[serde(default = "default_captures")]
    pub captures: PathBuf,
    /// Overrides of the base config for every run (dotted keys, as an ablation's `set`).
    #[serde(default)]
    pub set: toml::Table,
    #[serde(default)]
    pub output: Option<PathBuf>,
}

fn default_captures() -> PathBuf {
    PathBuf::from("results/fidelity/captures")
}

/// One lattice spacing against exact observations on one split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SplitFidelity {
    pub dataset: String,
    pub split: String,
    /// Episodes both runs scored.
    pub episodes: usize,
    /// Means of this run (rates as fractions, NE in metres).
    pub sr: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub ne: f64,
    /// This run minus the exact run, per metric.
    pub difference: BTreeMap<String, PairedDifference>,
    /// Episodes that fail with exact observations and succeed here, and the other way.
    pub gained: Vec<String>,
    pub lost: Vec<String>,
    /// Per-episode mean snap distance (m): mean, median, 90th percentile, largest.
    pub snap: [f64; 4],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SpacingFidelity {
    pub spacing: f64,
    pub run_dir: PathBuf,
    /// The captures the episodes need at this spacing: bytes and lattice nodes.
    pub capture_bytes: u64,
    pub lattice_nodes: usize,
    pub episodes_per_second: f64,
    pub splits: Vec<SplitFidelity>,
}

/// `fidelity.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FidelityReport {
    pub format_version: FormatVersion,
    pub name: String,
    pub base: PathBuf,
    pub agent: String,
    pub default_spacing: f64,
    pub exact_run_dir: PathBuf,
    pub exact_episodes_per_second: f64,
    /// The exact run's rows (the reference every spacing is paired with).
    pub exact: Vec<SummaryRow>,
    pub spacings: Vec<SpacingFidelity>,
}

pub struct FidelityOutcome {
    pub dir: PathBuf,
    pub report: FidelityReport,
    pub markdown: String,
}

/// "0.25", "0.5", "1": a spacing as a folder and variant name.
pub fn spacing_name(s: f64) -> String {
    let t = format!("{s:.3}");
    t.trim_end_matches('0').trim_end_matches('.').to_string()
}

impl FidelityConfig {
    pub fn load(path: &Path) -> Result<Self, FidelityError> {
        let text = std::fs::read_to_string(path).map_err(|source| FidelityError::Io { path: path.to_path_buf(), source })?;
        let cfg: FidelityConfig = toml::from_str(&text).map_err(|e| FidelityError::Parse { path: path.to_path_buf(), message: e.to_string().trim_end().to_string() })?;
        let invalid = |reason: String| FidelityError::Invalid { path: path.to_path_buf(), reason };
        if cfg.spacings.is_empty() {
            return Err(invalid("spacings is empty: give the lattice spacings to measure, e.g. [0.25, 0.5, 1.0]".into()));
        }
        if let Some(s) = cfg.spacings.iter().chain(&cfg.default_spacing).find(|s| !(s.is_finite() && **s >= 0.05 && **s <= 5.0)) {
            return Err(invalid(format!("spacing {s} is outside 0.05..=5 m")));
        }
        if cfg.name.is_empty() || cfg.name.contains(['/', '\\']) {
            return Err(invalid("name must be a non-empty file name".into()));
        }
        Ok(cfg)
    }
}

/// The captures of `scenes` (scene id, profile) at `spacing` in `dir`, built from the plan
/// when missing or made at another spacing. Returns their total bytes and lattice nodes.
fn ensure_captures(plan: &SynthPlan, spacing: f64, dir: &Path, scenes: &BTreeSet<(String, String)>, profiles: &BTreeMap<String, crate::profile::SensorProfile>) -> Result<(u64, usize), FidelityError> {
    let mut plan = plan.clone();
    plan.lattice_spacing = spacing;
    let (mut bytes, mut nodes) = (0, 0);
    for (scene, profile) in scenes {
        let path = capture_for(dir, scene, profile);
        // A capture is read whole: open an existing one once, both to see whether it is at this
        // spacing and to count its nodes; only a rebuilt one is opened again.
        let existing = if path.is_file() { SceneCapture::open(&path).ok().filter(|c| (c.header.lattice.spacing - spacing).abs() < 1e-9) } else { None };
        let c = match existing {
            Some(c) => c,
            None => {
                let built = build_scene(&plan, scene, &profiles[profile])?;
                write_capture(&built, &path)?;
                SceneCapture::open(&path)?
            }
        };
        nodes += c.node_count();
        bytes += std::fs::metadata(&path).map_err(|source| FidelityError::Io { path: path.clone(), source })?.len();
    }
    Ok((bytes, nodes))
}

fn quantiles(mut v: Vec<f64>) -> [f64; 4] {
    if v.is_empty() {
        return [0.0; 4];
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    [v.iter().sum::<f64>() / v.len() as f64, q(0.5), q(0.9), v[v.len() - 1]]
}

/// Runs the exact run and a run per spacing, pairs them, writes `fidelity.{json,md,svg}`.
pub fn run_fidelity(cfg: &FidelityConfig, source: &Path, opts: &AblateOptions, reporter: &dyn Reporter) -> Result<FidelityOutcome, FidelityError> {
    let plan = SynthPlan::load(&cfg.plan)?;
    let default_spacing = cfg.default_spacing.unwrap_or(plan.lattice_spacing);
    let common = flatten_overrides(&cfg.set);
    let captures_of = |s: f64| cfg.captures.join(spacing_name(s));
    // The exact run first: an ablation pairs every variant with its first.
    let with = |extra: Vec<(&str, toml::Value)>| -> toml::Table {
        let mut t: toml::Table = common.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        for (k, v) in extra {
            t.insert(k.to_string(), v);
        }
        t
    };
    let mut variants = vec![VariantConfig {
        name: "exact".into(),
        row: None,
        set: with(vec![("episodes.observations", "exact".into()), ("episodes.plan", cfg.plan.display().to_string().into())]),
    }];
    for &s in &cfg.spacings {
        variants.push(VariantConfig { name: format!("lattice {} m", spacing_name(s)), row: None, set: with(vec![("episodes.scenes", captures_of(s).display().to_string().into())]) });
    }
    let ablation = AblationConfig {
        name: cfg.name.clone(),
        base: Base::Path(cfg.base.clone()),
        paper: None,
        table: None,
        metrics: vec!["SR".into(), "SPL".into(), "nDTW".into(), "NE".into()],
        references: None,
        output: AblationOutput { dir: cfg.output.clone().unwrap_or_else(|| PathBuf::from("results/fidelity")) },
        variants,
    };
    // The base with the common overrides, to learn which scenes the episodes need.
    let mut base = ablation.base_table()?;
    for (k, v) in &common {
        apply_override(&mut base, k, v.clone()).map_err(|reason| FidelityError::Invalid { path: source.to_path_buf(), reason: format!("set.{k}: {reason}") })?;
    }
    let text = toml::to_string(&base).map_err(|e| FidelityError::Invalid { path: source.to_path_buf(), reason: e.to_string() })?;
    let eval = EvalConfig::parse(&text, &cfg.base)?;
    if eval.episodes.scenes.is_some() {
        return Err(FidelityError::Invalid { path: source.to_path_buf(), reason: "the base config sets [episodes] scenes; fidelity chooses the captures of each spacing itself".into() });
    }
    let mut scenes = BTreeSet::new();
    let mut profiles = BTreeMap::new();
    for file in &eval.episodes.files {
        let set = EpisodeSet::read(file)?;
        for s in &set.info.scenes {
            scenes.insert((s.clone(), set.info.profile.name.clone()));
        }
        profiles.insert(set.info.profile.name.clone(), set.info.profile.clone());
    }
    let mut capture_stats = BTreeMap::new();
    for &s in &cfg.spacings {
        capture_stats.insert(spacing_name(s), ensure_captures(&plan, s, &captures_of(s), &scenes, &profiles)?);
    }
    let outcome = run_ablation(&ablation, source, opts, reporter)?;
    let exact = &outcome.summary.variants[0];

    let mut spacings = Vec::new();
    for (v, &s) in outcome.summary.variants[1..].iter().zip(&cfg.spacings) {
        let cmp = compare_runs(&exact.run_dir, &v.run_dir)?;
        let recs = io::read_records_checked(&v.run_dir.join(results::EPISODES_FILE), Some(&v.summary.config_hash))?;
        let mut splits = Vec::new();
        for g in cmp.groups.iter().filter(|g| g.language.is_none()) {
            let row = v.summary.rows.iter().find(|r| r.dataset == g.dataset && r.split == g.split && r.language.is_none());
            let snaps = recs.iter().filter(|r| r.dataset == g.dataset && r.split == g.split).filter_map(|r| r.metrics.as_ref().map(|m| m.snap_distance)).collect();
            splits.push(SplitFidelity {
                dataset: g.dataset.clone(),
                split: g.split.clone(),
                episodes: g.episodes,
                sr: row.map_or(0.0, |r| r.summary.sr),
                spl: row.map_or(0.0, |r| r.summary.spl),
                ndtw: row.map_or(0.0, |r| r.summary.ndtw),
                ne: row.map_or(0.0, |r| r.summary.ne),
                difference: g.metrics.clone(),
                gained: g.gained.clone(),
                lost: g.lost.clone(),
                snap: quantiles(snaps),
            });
        }
        let (bytes, nodes) = &capture_stats[&spacing_name(s)];
        spacings.push(SpacingFidelity { spacing: s, run_dir: v.run_dir.clone(), capture_bytes: *bytes, lattice_nodes: *nodes, episodes_per_second: v.summary.episodes_per_second, splits });
    }
    let report = FidelityReport {
        format_version: FormatVersion::CURRENT,
        name: cfg.name.clone(),
        base: cfg.base.clone(),
        agent: exact.summary.agent.clone(),
        default_spacing,
        exact_run_dir: exact.run_dir.clone(),
        exact_episodes_per_second: exact.summary.episodes_per_second,
        exact: exact.summary.rows.clone(),
        spacings,
    };
    io::write_json(&outcome.dir.join(FIDELITY_FILE), &report)?;
    let markdown = write_outputs(&outcome.dir, &report)?;
    Ok(FidelityOutcome { dir: outcome.dir, report, markdown })
}

/// fidelity.md and fidelity.svg of a report; returns the Markdown.
fn write_outputs(dir: &Path, report: &FidelityReport) -> Result<String, FidelityError> {
    let markdown = fidelity_markdown(report);
    io::write_atomic(&dir.join("fidelity.md"), markdown.as_bytes())?;
    io::write_atomic(&dir.join("fidelity.svg"), fidelity_plot(report)?.as_bytes())?;
    Ok(markdown)
}

/// Rewrites fidelity.md and fidelity.svg of a finished fidelity folder from its fidelity.json.
pub fn rewrite_outputs(dir: &Path) -> Result<FidelityReport, FidelityError> {
    let report: FidelityReport = io::read_json(&dir.join(FIDELITY_FILE))?;
    write_outputs(dir, &report)?;
    Ok(report)
}

fn pts(d: &PairedDifference) -> String {
    format!("{:+.1} [{:+.1}, {:+.1}]", 100.0 * d.mean, 100.0 * d.ci95[0], 100.0 * d.ci95[1])
}

/// Whether |ΔSR| and |ΔSPL| are within 1 point, means and intervals.
fn within_a_point(f: &SplitFidelity) -> (bool, bool) {
    let ok = |name: &str| f.difference.get(name).map(|d| (d.mean.abs() <= 0.01, d.ci95[0] >= -0.01 && d.ci95[1] <= 0.01));
    let (sr, spl) = (ok("SR").unwrap_or((false, false)), ok("SPL").unwrap_or((false, false)));
    (sr.0 && spl.0, sr.1 && spl.1)
}

/// The report as Markdown: one table per split, a row per spacing.
pub fn fidelity_markdown(r: &FidelityReport) -> String {
    let mut out = format!("**Replay fidelity: {} ({}), lattice replay against exact observations**\n\n", r.name, r.agent);
    out += &format!("Exact run: {} ({:.2} episodes/s).\n\n", r.exact_run_dir.display(), r.exact_episodes_per_second);
    let splits: BTreeSet<(String, String)> = r.spacings.iter().flat_map(|s| s.splits.iter().map(|f| (f.dataset.clone(), f.split.clone()))).collect();
    for (dataset, split) in splits {
        let exact = r.exact.iter().find(|row| row.dataset == dataset && row.split == split && row.language.is_none());
        out += &format!("*{dataset} {split}*");
        if let Some(e) = exact {
            out += &format!(" (exact: {} episodes, SR {:.1}, SPL {:.1}, nDTW {:.1}, NE {:.2} m)", e.summary.episodes, 100.0 * e.summary.sr, 100.0 * e.summary.spl, 100.0 * e.summary.ndtw, e.summary.ne);
        }
        out += "\n\n| Spacing | SR | SPL | nDTW | NE | ΔSR | ΔSPL | ΔnDTW | ΔNE (m) | gained / lost | snap mean / p50 / p90 / max (m) | captures | nodes | episodes/s |\n";
        out += "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for s in &r.spacings {
            let Some(f) = s.splits.iter().find(|f| f.dataset == dataset && f.split == split) else { continue };
            let d = |m: &str| f.difference.get(m).map_or("–".into(), pts);
            let ne = f.difference.get("NE").map_or("–".into(), |d| format!("{:+.2} [{:+.2}, {:+.2}]", d.mean, d.ci95[0], d.ci95[1]));
            let mark = if (s.spacing - r.default_spacing).abs() < 1e-9 { " (default)" } else { "" };
            out += &format!(
                "| {} m{mark} | {:.1} | {:.1} | {:.1} | {:.2} | {} | {} | {} | {ne} | {} / {} | {:.3} / {:.3} / {:.3} / {:.3} | {:.1} MB | {} | {:.2} |\n",
                spacing_name(s.spacing),
                100.0 * f.sr,
                100.0 * f.spl,
                100.0 * f.ndtw,
                f.ne,
                d("SR"),
                d("SPL"),
                d("nDTW"),
                f.gained.len(),
                f.lost.len(),
                f.snap[0],
                f.snap[1],
                f.snap[2],
                f.snap[3],
                s.capture_bytes as f64 / 1e6,
                s.lattice_nodes,
                s.episodes_per_second
            );
        }
        if let Some(f) = r.spacings.iter().find(|s| (s.spacing - r.default_spacing).abs() < 1e-9).and_then(|s| s.splits.iter().find(|f| f.dataset == dataset && f.split == split)) {
            let (means, intervals) = within_a_point(f);
            out += &format!(
                "\nGoal (|ΔSR| <= 1 and |ΔSPL| <= 1 point at {} m): means {}, 95 % intervals {}.\n",
                spacing_name(r.default_spacing),
                if means { "within" } else { "NOT within" },
                if intervals { "within" } else { "NOT within" }
            );
            for (what, ids) in [("gained", &f.gained), ("lost", &f.lost)] {
                if !ids.is_empty() {
                    out += &format!("Episodes {what} at {} m: {}.\n", spacing_name(r.default_spacing), ids.join(", "));
                }
            }
        }
        out += "\n";
    }
    out += "Differences are lattice minus exact, paired over the episodes both scored, with 95 % paired bootstrap intervals; rates in points. gained / lost: episodes that fail with exact observations and succeed with the lattice, and the other way.\n";
    out
}

/// |ΔSR| and |ΔSPL| (points) against spacing, a line per split and metric.
pub fn fidelity_plot(r: &FidelityReport) -> Result<String, crate::report::plots::PlotError> {
    use crate::report::plots::{line_chart_svg, Series};
    let splits: BTreeSet<(String, String)> = r.spacings.iter().flat_map(|s| s.splits.iter().map(|f| (f.dataset.clone(), f.split.clone()))).collect();
    let mut series = Vec::new();
    for (dataset, split) in &splits {
        for metric in ["SR", "SPL"] {
            let points: Vec<(f64, f64)> = r
                .spacings
                .iter()
                .filter_map(|s| {
                    let f = s.splits.iter().find(|f| &f.dataset == dataset && &f.split == split)?;
                    Some((s.spacing, 100.0 * f.difference.get(metric)?.mean.abs()))
                })
                .collect();
            series.push(Series { name: format!("|Δ{metric}| {dataset} {split}"), points, dashed: metric == "SPL" });
        }
        // How many outcomes the approximation changes, whatever their balance.
        let flips: Vec<(f64, f64)> = r
            .spacings
            .iter()
            .filter_map(|s| {
                let f = s.splits.iter().find(|f| &f.dataset == dataset && &f.split == split)?;
                Some((s.spacing, 100.0 * (f.gained.len() + f.lost.len()) as f64 / f.episodes.max(1) as f64))
            })
            .collect();
        series.push(Series { name: format!("flipped episodes (%) {dataset} {split}"), points: flips, dashed: false });
    }
    line_chart_svg(&format!("Lattice replay against exact observations ({})", r.agent), "lattice spacing (m)", "|difference| (points), flipped (% of episodes)", &series, (640, 400))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spacing_names() {
        assert_eq!((spacing_name(0.25), spacing_name(0.5), spacing_name(1.0), spacing_name(0.125)), ("0.25".into(), "0.5".into(), "1".into(), "0.125".into()));
    }

    #[test]
    fn quantiles_of_snaps() {
        assert_eq!(quantiles(vec![]), [0.0; 4]);
        let q = quantiles(vec![0.4, 0.1, 0.2, 0.3, 0.0]);
        assert!((q[0] - 0.2).abs() < 1e-12 && q[1] == 0.2 && q[2] == 0.4 && q[3] == 0.4, "{q:?}");
    }

    #[test]
    fn the_goal_needs_mean_and_interval_within_a_point() {
        let d = |mean: f64, lo: f64, hi: f64| PairedDifference { episodes: 60, mean, ci95: [lo, hi] };
        let mut f = SplitFidelity { dataset: "r2r-ce".into(), split: "val_unseen".into(), episodes: 60, sr: 0.1, spl: 0.1, ndtw: 0.3, ne: 9.0, difference: BTreeMap::new(), gained: vec![], lost: vec![], snap: [0.0; 4] };
        f.difference.insert("SR".into(), d(0.0, 0.0, 0.0));
        f.difference.insert("SPL".into(), d(0.005, -0.002, 0.012));
        assert_eq!(within_a_point(&f), (true, false));
        f.difference.insert("SR".into(), d(-0.0167, -0.05, 0.0));
        assert_eq!(within_a_point(&f), (false, false));
    }
}

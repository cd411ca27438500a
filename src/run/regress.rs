//! `vln regress`: a run against a baseline, metric by metric and episode by episode. A
//! baseline is a committed `Baseline` file, or another run (its folder or its summary.json).

use crate::results::{self, Baseline, FormatVersion, ResultsError, RunSummary, SummaryRow, EPISODES_FILE, SUMMARY_FILE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RegressError {
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error("{}: {reason}", path.display())]
    Invalid { path: PathBuf, reason: String },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    pub row: String,
    pub metric: &'static str,
    pub baseline: f64,
    pub run: f64,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Comparison {
    pub moved: Vec<Finding>,
    /// Rows of the baseline the run lacks.
    pub missing_rows: Vec<String>,
    /// Episodes whose success changed: (key, baseline success, run success).
    pub flipped: Vec<(String, bool, bool)>,
    /// Baseline episodes the run did not score.
    pub missing_episodes: Vec<String>,
    /// Run episodes the baseline does not have.
    pub new_episodes: Vec<String>,
}

impl Comparison {
    /// Everything must match: a success flip fails even when the rates stay equal (two
    /// episodes flipping in opposite directions), and so does an episode only one side has.
    pub fn passed(&self) -> bool {
        self.moved.is_empty() && self.missing_rows.is_empty() && self.flipped.is_empty() && self.missing_episodes.is_empty() && self.new_episodes.is_empty()
    }
}

/// The run folder a `--run`/`--baseline` path names: the folder itself, or its summary.json's.
pub fn run_dir_of(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.to_path_buf()
    } else {
        path.parent().map(Path::to_path_buf).unwrap_or_default()
    }
}

/// A run folder as a baseline: its summary and the success of each of its episodes. The
/// records must all be the summary's run (records of other runs are an error naming them).
pub fn baseline_of_run(dir: &Path) -> Result<Baseline, RegressError> {
    let summary = results::io::load_summary(dir)?;
    let records = results::io::read_records_checked(&dir.join(EPISODES_FILE), Some(&summary.config_hash))?;
    let success = records.iter().filter_map(|r| r.succeeded().map(|s| (r.key_string(), s))).collect();
    Ok(Baseline { format_version: FormatVersion::CURRENT, summary, success })
}

/// Read a baseline: a `Baseline` file, or a run's folder or summary.json.
pub fn load_baseline(path: &Path) -> Result<Baseline, RegressError> {
    if path.is_dir() || path.file_name().is_some_and(|n| n == SUMMARY_FILE) {
        return baseline_of_run(&run_dir_of(path));
    }
    Ok(results::io::read_json(path)?)
}

fn label(r: &SummaryRow) -> String {
    r.label()
}

/// Compare a run with a baseline. Tolerances are absolute: `rate_tol` for SR, OSR, SPL,
/// nDTW, sDTW (fractions), `dist_tol` for TL and NE (metres); both must be finite and >= 0.
pub fn compare(base: &Baseline, run: &RunSummary, run_success: &BTreeMap<String, bool>, rate_tol: f64, dist_tol: f64) -> Comparison {
    let mut out = Comparison::default();
    let rows: BTreeMap<String, &SummaryRow> = run.rows.iter().map(|r| (label(r), r)).collect();
    for b in &base.summary.rows {
        let label = label(b);
        let Some(r) = rows.get(&label) else {
            out.missing_rows.push(label);
            continue;
        };
        let (bs, rs) = (&b.summary, &r.summary);
        let checks: [(&'static str, f64, f64, f64); 7] = [
            ("TL", bs.tl, rs.tl, dist_tol),
            ("NE", bs.ne, rs.ne, dist_tol),
            ("OSR", bs.osr, rs.osr, rate_tol),
            ("SR", bs.sr, rs.sr, rate_tol),
            ("SPL", bs.spl, rs.spl, rate_tol),
            ("nDTW", bs.ndtw, rs.ndtw, rate_tol),
            ("sDTW", bs.sdtw, rs.sdtw, rate_tol),
        ];
        for (metric, bv, rv, tol) in checks {
            // A tiny slack absorbs float printing, not behaviour; NaN on either side moves.
            if !((bv - rv).abs() <= tol + 1e-9) {
                out.moved.push(Finding { row: label.clone(), metric, baseline: bv, run: rv });
            }
        }
        if bs.episodes != rs.episodes {
            out.moved.push(Finding { row: label.clone(), metric: "episodes", baseline: bs.episodes as f64, run: rs.episodes as f64 });
        }
    }
    for (k, &b) in &base.success {
        match run_success.get(k) {
            Some(&r) if r != b => out.flipped.push((k.clone(), b, r)),
            Some(_) => {}
            None => out.missing_episodes.push(k.clone()),
        }
    }
    out.new_episodes = run_success.keys().filter(|k| !base.success.contains_key(*k)).cloned().collect();
    out
}

/// A tolerance from the command line: finite and not negative.
pub fn check_tolerance(flag: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{flag} {v}: must be a finite number >= 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base(success: &[(&str, bool)]) -> Baseline {
        let summary: RunSummary = serde_json::from_value(serde_json::json!({
            "format_version": "1.0", "config_hash": "h", "name": "b", "agent": "oracle", "convention": "vlnce", "seed": 0, "threads": 1,
            "episodes_files": [], "data_sources": [], "models": [], "rows": [], "episodes_run": 0, "episodes_total": 0,
            "wall_seconds": 0.0, "episodes_per_second": 0.0, "vln_version": "0"
        }))
        .unwrap();
        Baseline { format_version: FormatVersion::CURRENT, summary, success: success.iter().map(|(k, v)| (k.to_string(), *v)).collect() }
    }

    fn run(success: &[(&str, bool)]) -> BTreeMap<String, bool> {
        success.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }

    #[test]
    fn opposite_flips_fail_even_though_sr_is_unchanged() {
        let b = base(&[("a", true), ("b", false)]);
        let c = compare(&b, &b.summary, &run(&[("a", false), ("b", true)]), 0.0, 0.0);
        assert!(c.moved.is_empty());
        assert_eq!(c.flipped.len(), 2);
        assert!(!c.passed());
    }

    #[test]
    fn episodes_on_one_side_only_fail() {
        let b = base(&[("a", true)]);
        let c = compare(&b, &b.summary, &run(&[("a", true), ("new", true)]), 0.0, 0.0);
        assert_eq!(c.new_episodes, ["new"]);
        assert!(!c.passed());
        let c = compare(&b, &b.summary, &run(&[]), 0.0, 0.0);
        assert_eq!(c.missing_episodes, ["a"]);
        assert!(!c.passed());
        assert!(compare(&b, &b.summary, &run(&[("a", true)]), 0.0, 0.0).passed());
    }

    #[test]
    fn tolerances_must_be_finite_and_not_negative() {
        assert!(check_tolerance("--tolerance", f64::NAN).is_err());
        assert!(check_tolerance("--tolerance", -0.1).is_err());
        assert!(check_tolerance("--tolerance", f64::INFINITY).is_err());
        assert_eq!(check_tolerance("--tolerance", 0.01), Ok(0.01));
    }
}

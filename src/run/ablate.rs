//! `vln ablate`: a base eval config and named variants, each a set of overrides (dotted keys
//! into the config's TOML, e.g. `"agent.fusion" = "late"`), run one after another and written
//! as one table (and beside the paper's table when the config names one).
//!
//! Overrides are applied to the TOML table before it is parsed as an [`EvalConfig`], so a key
//! the config does not know is the parser's error; agent options are checked by building every
//! variant's agent before the first run, so a typo fails in seconds, not after hours.

use super::config::{ConfigError, EvalConfig};
use super::eval::{run_eval, utc_stamp, EvalError, RunOptions};
use super::folder::{create_unique, FolderError};
use super::progress::Reporter;
use crate::agents;
use crate::report::paper::{self, PaperError, Provenance, VariantRun};
use crate::report::{ablation::{ablation_table, difference_table}, write_tables, Table};
use crate::results::{self, AblationSummary, FormatVersion, ResultsError, VariantSummary};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const ABLATION_FILE: &str = "ablation.json";

#[derive(Debug, thiserror::Error)]
pub enum AblateError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error("base config: {0}")]
    Base(Box<ConfigError>),
    #[error("variant `{variant}`: {message}")]
    Variant { variant: String, message: String },
    #[error("{}: variant `{variant}`: [agent]: {source}", config.display())]
    VariantAgent { config: PathBuf, variant: String, #[source] source: Box<crate::agents::AgentError> },
    #[error("variant `{variant}`: {source}")]
    Run { variant: String, source: Box<EvalError> },
    #[error(transparent)]
    Paper(#[from] PaperError),
    #[error(transparent)]
    Results(#[from] ResultsError),
    #[error(transparent)]
    Folder(#[from] FolderError),
}

/// The ablation config (TOML). Unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationConfig {
    /// Names the output directory and the table.
    pub name: String,
    /// The base eval config: a path (from the current directory), or the config inline.
    pub base: Base,
    /// The paper (seed id, name or pipeline) whose table the result is laid beside.
    #[serde(default)]
    pub paper: Option<String>,
    /// That paper's table number ("2", "II").
    #[serde(default)]
    pub table: Option<String>,
    /// Metric columns of the table when no paper table gives them (default TL NE OSR SR SPL).
    #[serde(default)]
    pub metrics: Vec<String>,
    /// Where the reference JSON lives (default results/reference).
    #[serde(default)]
    pub references: Option<PathBuf>,
    #[serde(default)]
    pub output: AblationOutput,
    pub variants: Vec<VariantConfig>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Base {
    Path(PathBuf),
    Inline(toml::Table),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationOutput {
    /// Ablations are written to `<dir>/<name>-<UTC time>/`.
    #[serde(default = "default_out")]
    pub dir: PathBuf,
}

impl Default for AblationOutput {
    fn default() -> Self {
        Self { dir: default_out() }
    }
}

fn default_out() -> PathBuf {
    PathBuf::from("results/ablations")
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    pub name: String,
    /// The paper row it stands for (method name or 1-based index); default: the row whose
    /// options the variant's agent options match.
    #[serde(default)]
    pub row: Option<RowRef>,
    /// Overrides: dotted keys from the config's root; nested tables mean their leaves.
    #[serde(default)]
    pub set: toml::Table,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RowRef {
    Index(usize),
    Name(String),
}

impl RowRef {
    fn as_string(&self) -> String {
        match self {
            RowRef::Index(i) => i.to_string(),
            RowRef::Name(s) => s.clone(),
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct AblateOptions {
    pub threads: Option<usize>,
    pub out: Option<PathBuf>,
    pub limit: Option<usize>,
}

pub struct AblateOutcome {
    pub dir: PathBuf,
    pub summary: AblationSummary,
    /// The ablation in its own layout.
    pub table: Table,
    /// Beside the paper's table, when the config names one.
    pub paper_table: Option<Table>,
}

impl AblationConfig {
    pub fn load(path: &Path) -> Result<Self, AblateError> {
        let text = std::fs::read_to_string(path).map_err(|source| AblateError::Io { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self, AblateError> {
        let cfg: AblationConfig = toml::from_str(text).map_err(|e| AblateError::Parse { path: path.to_path_buf(), message: e.to_string().trim_end().to_string() })?;
        let invalid = |reason: String| AblateError::Invalid { path: path.to_path_buf(), reason };
        if cfg.name.is_empty() || cfg.name.contains(['/', '\\']) {
            return Err(invalid("name must be a non-empty file name".into()));
        }
        if cfg.variants.is_empty() {
            return Err(invalid("no [[variants]]".into()));
        }
        let mut seen = std::collections::BTreeSet::new();
        for v in &cfg.variants {
            if v.name.is_empty() || v.name.contains(['/', '\\']) {
                return Err(invalid(format!("variant name `{}` must be a non-empty file name", v.name)));
            }
            if !seen.insert(v.name.as_str()) {
                return Err(invalid(format!("two variants are named `{}`", v.name)));
            }
        }
        if cfg.table.is_some() && cfg.paper.is_none() {
            return Err(invalid("`table` needs `paper`".into()));
        }
        Ok(cfg)
    }

    /// The base config's TOML table.
    pub fn base_table(&self) -> Result<toml::Table, AblateError> {
        match &self.base {
            Base::Inline(t) => Ok(t.clone()),
            Base::Path(p) => {
                let text = std::fs::read_to_string(p).map_err(|source| AblateError::Base(Box::new(ConfigError::Io { path: p.clone(), source })))?;
                toml::from_str(&text).map_err(|e| AblateError::Base(Box::new(ConfigError::Parse { path: p.clone(), message: e.to_string().trim_end().to_string() })))
            }
        }
    }

    fn base_name(&self) -> String {
        match &self.base {
            Base::Path(p) => p.display().to_string(),
            Base::Inline(_) => "inline".into(),
        }
    }
}

/// Flatten `set` to dotted keys: `{agent = {fusion = "late"}}` and `{"agent.fusion" = "late"}`
/// both give `agent.fusion`.
pub fn flatten_overrides(set: &toml::Table) -> BTreeMap<String, toml::Value> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut BTreeMap<String, toml::Value>) {
        for (k, v) in t {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(inner) if !inner.is_empty() => walk(&key, inner, out),
                _ => {
                    out.insert(key, v.clone());
                }
            }
        }
    }
    let mut out = BTreeMap::new();
    walk("", set, &mut out);
    out
}

/// Set `dotted` in `table`, creating the tables on the way. A part that names a value, not a
/// table, is an error naming the key.
pub fn apply_override(table: &mut toml::Table, dotted: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = dotted.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("override key `{dotted}` has an empty part"));
    }
    let (last, path) = parts.split_last().ok_or_else(|| format!("override key `{dotted}` is empty"))?;
    let mut cur = table;
    for (i, p) in path.iter().enumerate() {
        let entry = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry.as_table_mut().ok_or_else(|| format!("override key `{dotted}`: `{}` is a value, not a table", parts[..=i].join(".")))?;
    }
    cur.insert(last.to_string(), value);
    Ok(())
}

/// A variant's effective config: the base table with its overrides, parsed and checked.
pub fn variant_config(base: &toml::Table, ablation: &AblationConfig, v: &VariantConfig, source: &Path) -> Result<(EvalConfig, toml::Table, BTreeMap<String, toml::Value>), AblateError> {
    let err = |message: String| AblateError::Variant { variant: v.name.clone(), message };
    let overrides = flatten_overrides(&v.set);
    let mut table = base.clone();
    for (k, val) in &overrides {
        apply_override(&mut table, k, val.clone()).map_err(err)?;
    }
    let text = toml::to_string(&table).map_err(|e| err(format!("cannot write the config: {e}")))?;
    // Name the merged text after the base: the parser's line numbers refer to it, not to `source`.
    let merged = PathBuf::from(format!("{} + overrides of {}", ablation.base_name(), source.display()));
    let mut cfg = EvalConfig::parse(&text, &merged).map_err(|e| {
        let mut m = e.to_string();
        // Name the override keys the parser's complaint is about.
        let named: Vec<&String> = overrides.keys().filter(|k| k.rsplit('.').next().is_some_and(|leaf| m.contains(&format!("`{leaf}`")))).collect();
        if !named.is_empty() {
            m = format!("override {}: {m}", named.iter().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", "));
        }
        err(m)
    })?;
    cfg.name = format!("{}-{}", ablation.name, v.name);
    cfg.output.print_table = false;
    Ok((cfg, table, overrides))
}

/// Run every variant and write the ablation directory.
pub fn run_ablation(ablation: &AblationConfig, source: &Path, opts: &AblateOptions, reporter: &dyn Reporter) -> Result<AblateOutcome, AblateError> {
    let base = ablation.base_table()?;
    let mut prepared = Vec::new();
    for v in &ablation.variants {
        prepared.push((v, variant_config(&base, ablation, v, source)?));
    }
    // The paper table first: an unknown paper should not wait for the runs.
    let references = ablation.references.clone().unwrap_or_else(paper::default_dir);
    let reference = match &ablation.paper {
        Some(name) => {
            let papers = paper::load_dir(&references)?;
            let p = paper::find_paper(&papers, name)?.clone();
            let t = match &ablation.table {
                Some(n) => paper::find_table(&p, n)?.clone(),
                None => p.tables.iter().find(|t| t.kind == paper::TableKind::Ablation).cloned().ok_or_else(|| PaperError::NoMatch(format!("{} has no ablation table", p.paper.name)))?,
            };
            Some((p, t))
        }
        None => None,
    };
    // Every agent builds before anything runs.
    for (v, (cfg, _, _)) in &prepared {
        let variant_err = |message: String| AblateError::Variant { variant: v.name.clone(), message };
        let cfg = cfg.with_overrides(opts.threads, None, opts.limit).map_err(variant_err)?;
        let mut ctx = agents::BuildContext::new(cfg.threads(), cfg.seed);
        ctx.ort_library = cfg.runtime.library.clone();
        ctx.device = cfg.device();
        agents::build(cfg.agent_name(), &cfg.agent_options(), &ctx)
            .map_err(|e| AblateError::VariantAgent { config: source.to_path_buf(), variant: v.name.clone(), source: Box::new(e) })?;
    }

    let dir = create_unique(&opts.out.clone().unwrap_or_else(|| ablation.output.dir.clone()), &format!("{}-{}", ablation.name, utc_stamp()))?;
    let config_text = toml::to_string(ablation).map_err(|e| AblateError::Invalid { path: source.to_path_buf(), reason: e.to_string() })?;
    results::io::write_atomic(&dir.join("ablation.toml"), config_text.as_bytes())?;
    let run_opts = RunOptions { resume: None, threads: opts.threads, out: Some(dir.join("runs")), limit: opts.limit, shard: None, feature_store: None };
    let mut variants = Vec::new();
    for (v, (cfg, table, overrides)) in prepared {
        let outcome = run_eval(&cfg, &run_opts, reporter).map_err(|source| AblateError::Run { variant: v.name.clone(), source: Box::new(source) })?;
        variants.push(VariantSummary {
            name: v.name.clone(),
            row: v.row.as_ref().map(RowRef::as_string),
            overrides,
            config: table,
            agent_options: cfg.agent_options(),
            run_dir: outcome.dir,
            summary: outcome.summary,
        });
    }
    let differences = variant_differences(&variants)?;
    let summary = AblationSummary {
        format_version: FormatVersion::CURRENT,
        differences,
        name: ablation.name.clone(),
        base: ablation.base_name(),
        paper: reference.as_ref().map(|(p, _)| p.paper.name.clone()),
        table: reference.as_ref().map(|(_, t)| t.number.clone()),
        metrics: ablation.metrics.clone(),
        variants,
    };
    results::io::write_json(&dir.join(ABLATION_FILE), &summary)?;
    let table = ablation_table(&summary, reference.as_ref().map(|(_, t)| t));
    write_tables(&dir, "table", &table)?;
    if !summary.differences.is_empty() {
        write_tables(&dir, "differences", &difference_table(&summary))?;
    }
    let paper_table = reference.as_ref().map(|(p, t)| beside_paper(&summary, &p.paper, t));
    if let Some(pt) = &paper_table {
        write_tables(&dir, "paper", pt)?;
    }
    Ok(AblateOutcome { dir, summary, table, paper_table })
}

/// Every variant against the first, per (dataset, split), paired over the episodes both
/// scored, with the base's seed and bootstrap size.
pub fn variant_differences(variants: &[VariantSummary]) -> Result<Vec<crate::results::VariantDifference>, AblateError> {
    use crate::results::{EpisodeKey, EpisodeRecord, VariantDifference};
    let Some((base, rest)) = variants.split_first() else { return Ok(Vec::new()) };
    let load = |v: &VariantSummary| -> Result<BTreeMap<EpisodeKey, EpisodeRecord>, AblateError> {
        let recs = results::io::read_records_checked(&v.run_dir.join(results::EPISODES_FILE), Some(&v.summary.config_hash))?;
        Ok(recs.into_iter().filter(|r| r.metrics.is_some()).map(|r| (r.key(), r)).collect())
    };
    let base_recs = load(base)?;
    let resamples = base.summary.rows.first().map_or(crate::metrics::aggregate::BOOTSTRAP_RESAMPLES, |r| r.summary.bootstrap_resamples.max(1));
    let mut out = Vec::new();
    for v in rest {
        let recs = load(v)?;
        let mut splits: Vec<(String, String)> = base.summary.rows.iter().filter(|r| r.language.is_none()).map(|r| (r.dataset.clone(), r.split.clone())).collect();
        splits.dedup();
        for (dataset, split) in splits {
            let pairs: Vec<(&EpisodeRecord, &EpisodeRecord)> =
                base_recs.iter().filter(|(k, _)| k.0 == dataset && k.1 == split).filter_map(|(k, a)| recs.get(k).map(|b| (a, b))).collect();
            let metrics = super::compare::paired_metrics(&pairs, base.summary.seed, resamples);
            let flip = |from: bool| pairs.iter().filter(|(a, b)| a.succeeded() == Some(from) && b.succeeded() == Some(!from)).count();
            out.push(VariantDifference { variant: v.name.clone(), base: base.name.clone(), dataset, split, episodes: pairs.len(), gained: flip(false), lost: flip(true), metrics });
        }
    }
    Ok(out)
}

/// The ablation beside a paper table.
pub fn beside_paper(summary: &AblationSummary, info: &paper::PaperInfo, table: &paper::PaperTable) -> Table {
    let runs: Vec<VariantRun> =
        summary.variants.iter().map(|v| VariantRun { name: &v.name, agent_options: &v.agent_options, row: v.row.as_deref(), summary: &v.summary }).collect();
    let provenance = summary.variants.first().map(|v| Provenance::new(&v.summary, Some(&v.agent_options))).unwrap_or_default();
    paper::beside_ablation(info, table, &runs, &provenance)
}

/// Load `ablation.json` from an ablation directory (or the file itself).
pub fn load_ablation(path: &Path) -> Result<AblationSummary, AblateError> {
    let file = if path.is_dir() { path.join(ABLATION_FILE) } else { path.to_path_buf() };
    Ok(results::io::read_json(&file)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
name = "b"
[episodes]
files = ["a.mcap"]
[agent]
name = "random"
"#;

    fn ablation(variants: &str) -> AblationConfig {
        let text = format!("name = \"abl\"\n[base]\n{}\n{variants}", BASE.replace("[episodes]", "[base.episodes]").replace("[agent]", "[base.agent]"));
        AblationConfig::parse(&text, Path::new("abl.toml")).unwrap()
    }

    #[test]
    fn overrides_set_nested_keys_and_flatten() {
        let a = ablation("[[variants]]\nname = \"v\"\nset = { \"agent.stop\" = 0.5, \"metrics.max_steps\" = 300 }\n[[variants]]\nname = \"w\"\n[variants.set.agent]\nforward = 0.5\n");
        let base = a.base_table().unwrap();
        let (cfg, _, ov) = variant_config(&base, &a, &a.variants[0], Path::new("abl.toml")).unwrap();
        assert_eq!(cfg.metrics.max_steps, 300);
        assert_eq!(cfg.agent_options().get("stop").and_then(|v| v.as_float()), Some(0.5));
        assert_eq!(cfg.name, "abl-v");
        assert_eq!(ov.keys().collect::<Vec<_>>(), ["agent.stop", "metrics.max_steps"]);
        let (_, _, ov) = variant_config(&base, &a, &a.variants[1], Path::new("abl.toml")).unwrap();
        assert_eq!(ov.keys().collect::<Vec<_>>(), ["agent.forward"]);
    }

    #[test]
    fn unknown_override_key_names_the_variant_and_the_key() {
        let a = ablation("[[variants]]\nname = \"typo\"\nset = { \"metrics.max_step\" = 3 }\n");
        let e = variant_config(&a.base_table().unwrap(), &a, &a.variants[0], Path::new("abl.toml")).unwrap_err().to_string();
        assert!(e.contains("variant `typo`") && e.contains("metrics.max_step") && e.contains("max_step"), "{e}");
        let a = ablation("[[variants]]\nname = \"top\"\nset = { \"sed\" = 3 }\n");
        let e = variant_config(&a.base_table().unwrap(), &a, &a.variants[0], Path::new("abl.toml")).unwrap_err().to_string();
        assert!(e.contains("variant `top`") && e.contains("`sed`"), "{e}");
    }

    #[test]
    fn override_through_a_value_is_an_error() {
        let mut t: toml::Table = toml::from_str("name = \"x\"").unwrap();
        let e = apply_override(&mut t, "name.first", toml::Value::Integer(1)).unwrap_err();
        assert!(e.contains("name.first") && e.contains("`name` is a value"), "{e}");
        assert!(apply_override(&mut t, "a..b", toml::Value::Integer(1)).is_err());
    }

    #[test]
    fn config_errors() {
        let bad = |text: &str| AblationConfig::parse(text, Path::new("a.toml")).unwrap_err().to_string();
        assert!(bad("name = \"a\"\nbase = \"b.toml\"\nvariants = []").contains("no [[variants]]"));
        assert!(bad("name = \"a\"\nbase = \"b.toml\"\n[[variants]]\nname = \"x\"\n[[variants]]\nname = \"x\"").contains("two variants"));
        assert!(bad("name = \"a\"\nbase = \"b.toml\"\nvariant = 1").contains("variant"));
        assert!(bad("name = \"a\"\nbase = \"b.toml\"\ntable = \"2\"\n[[variants]]\nname = \"x\"").contains("needs `paper`"));
        let e = AblationConfig::parse("name = \"a\"\nbase = \"missing.toml\"\n[[variants]]\nname = \"x\"", Path::new("a.toml")).unwrap().base_table().unwrap_err().to_string();
        assert!(e.contains("missing.toml"), "{e}");
    }
}

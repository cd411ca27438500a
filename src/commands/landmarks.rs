use super::{ExitStatus, UsageError};
use crate::cli::{LandmarksCommand, LandmarksEsrArgs};
use serde::Serialize;
use std::collections::BTreeMap;
use vln::agents::smart::landmarks::{esr, esr_recall, extract, LandmarkError, LandmarkSource};
use vln::format::episodes::EpisodeSet;
use vln::metrics::aggregate::BOOTSTRAP_RESAMPLES;
use vln::metrics::paired_difference;
use vln::report::{paper, Table, DASH};

/// The bootstrap of the ESR intervals (fixed, so that the figures are reproducible).
const BOOTSTRAP_SEED: u64 = 0;

pub fn landmarks(cmd: LandmarksCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        LandmarksCommand::Esr(args) => esr_command(args),
    }
}

/// A mean with its bootstrap 95 % percentile interval.
#[derive(Debug, Clone, Copy, Serialize)]
struct Mean {
    mean: f64,
    ci95: [f64; 2],
}

/// The mean of `values` and its interval, by the paired bootstrap of `metrics::paired` taken
/// against zeros (the difference `values - 0` is the values themselves). None when empty.
fn mean_ci(values: &[f64]) -> Option<Mean> {
    if values.is_empty() {
        return None;
    }
    let d = paired_difference(&vec![0.0; values.len()], values, BOOTSTRAP_SEED, BOOTSTRAP_RESAMPLES);
    Some(Mean { mean: d.mean, ci95: d.ci95 })
}

/// One episodes file and language.
#[derive(Debug, Clone, Serialize)]
struct Row {
    file: String,
    dataset: String,
    split: String,
    language: String,
    /// Instructions of this language in the file.
    instructions: usize,
    /// Instructions with annotations that the extractor read.
    scored: usize,
    /// Instructions the extractor does not read (the rules extractor: not English).
    not_covered: usize,
    /// Instructions without landmark annotations (no ground truth).
    no_annotations: usize,
    esr: Option<Mean>,
    recall: Option<Mean>,
}

#[derive(Debug, Clone, Serialize)]
struct Reported {
    method: String,
    esr: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
struct Report {
    extractor: String,
    ground_truth: &'static str,
    definition: &'static str,
    recall_definition: &'static str,
    bootstrap_seed: u64,
    bootstrap_resamples: usize,
    synthetic: bool,
    rows: Vec<Row>,
    /// SMART Table 2 as printed (50 MP3D instructions; reference only).
    paper: Vec<Reported>,
}

#[derive(Default)]
struct Tally {
    instructions: usize,
    not_covered: usize,
    no_annotations: usize,
    esr: Vec<f64>,
    recall: Vec<f64>,
}

/// `vln landmarks esr`: the Extraction Success Rate of an extractor against the episodes'
/// landmark annotations, per episodes file and language, beside SMART's Table 2.
fn esr_command(args: LandmarksEsrArgs) -> anyhow::Result<ExitStatus> {
    let source: LandmarkSource = args.extractor.parse().map_err(|e: LandmarkError| UsageError(format!("--extractor: {e}")))?;
    let papers = paper::load_dir(&args.references)?;
    let smart = paper::find_paper(&papers, "smart")?;
    let table2 = paper::find_table(smart, "2")?;
    let reported: Vec<Reported> = table2.rows.iter().map(|r| Reported { method: r.method.clone(), esr: r.value("all", "ESR") }).collect();

    let mut rows = Vec::new();
    let mut synthetic = false;
    for path in &args.episodes {
        let set = EpisodeSet::read(path)?;
        synthetic |= set.info.source.starts_with("vln-synth");
        let mut by_language: BTreeMap<String, Tally> = BTreeMap::new();
        for ep in &set.episodes {
            let t = by_language.entry(ep.instruction.language.clone()).or_default();
            t.instructions += 1;
            let truth = match extract(ep, LandmarkSource::Annotations) {
                Ok(v) => v,
                Err(LandmarkError::NoAnnotations { .. }) => {
                    t.no_annotations += 1;
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            match extract(ep, source) {
                Ok(found) => {
                    t.esr.push(esr(&found, &truth));
                    t.recall.push(esr_recall(&found, &truth));
                }
                Err(LandmarkError::Language { .. }) => t.not_covered += 1,
                Err(e) => return Err(e.into()),
            }
        }
        for (language, t) in by_language {
            rows.push(Row {
                file: path.display().to_string(),
                dataset: set.info.dataset.clone(),
                split: set.info.split.clone(),
                language,
                instructions: t.instructions,
                scored: t.esr.len(),
                not_covered: t.not_covered,
                no_annotations: t.no_annotations,
                esr: mean_ci(&t.esr),
                recall: mean_ci(&t.recall),
            });
        }
    }
    let report = Report {
        extractor: source.to_string(),
        ground_truth: "the episodes' landmark annotations (primary landmark names, in order)",
        definition: "ESR = |LCS(L, L^)| / max(|L|, |L^|) per instruction, averaged; landmarks compared lowercased, articles removed, plurals stripped",
        recall_definition: "recall = |LCS(L, L^)| / |L^|",
        bootstrap_seed: BOOTSTRAP_SEED,
        bootstrap_resamples: BOOTSTRAP_RESAMPLES,
        synthetic,
        rows,
        paper: reported,
    };
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{}", table(&report).markdown());
    }
    Ok(ExitStatus::Success)
}

fn table(r: &Report) -> Table {
    let mut t = Table::new(
        format!("Landmark extraction: `{}` against the landmark annotations (SMART Sec. 5.2)", r.extractor),
        ["Episodes", "Language", "Instructions", "Scored", "ESR", "ESR 95% CI", "Recall", "Recall 95% CI", "Not covered", "No annotations"],
    );
    let f3 = |v: f64| format!("{v:.3}");
    let ci = |m: &Option<Mean>| m.map_or(DASH.to_string(), |m| format!("[{}, {}]", f3(m.ci95[0]), f3(m.ci95[1])));
    let mean = |m: &Option<Mean>| m.map_or(DASH.to_string(), |m| f3(m.mean));
    for row in &r.rows {
        t.push([
            format!("{}/{} ({})", row.dataset, row.split, row.file),
            row.language.clone(),
            row.instructions.to_string(),
            row.scored.to_string(),
            mean(&row.esr),
            ci(&row.esr),
            mean(&row.recall),
            ci(&row.recall),
            row.not_covered.to_string(),
            row.no_annotations.to_string(),
        ]);
    }
    for p in &r.paper {
        let esr = p.esr.map_or(DASH.to_string(), |v| format!("{v}"));
        t.push([format!("paper: {}", p.method), "en (MP3D)".into(), "50".into(), "50".into(), esr, DASH.into(), DASH.into(), DASH.into(), DASH.into(), DASH.into()]);
    }
    t.note(format!("{}; {}.", r.definition, r.recall_definition));
    t.note(format!(
        "95% intervals: bootstrap over instructions, {} resamples, seed {}. Not covered: instructions the extractor cannot read (the rules extractor reads English only); they are left out of ESR, not scored 0.",
        r.bootstrap_resamples, r.bootstrap_seed
    ));
    t.note("paper rows: SMART Table 2 as printed (reference only): GPT-3 and other language models and a spaCy baseline on 50 Matterport3D (R2R) instructions with the authors' own landmark annotations, ESR formula not in the text; not comparable with the rows above.");
    if r.synthetic {
        t.note("Episodes from vln synth: template instructions and generated annotations; not comparable with human-written instructions.");
    }
    t
}

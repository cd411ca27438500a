use super::ExitStatus;
use crate::cli::SynthArgs;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use vln::synth::dataset::synthesize;
use vln::synth::plan::SynthPlan;

pub fn synth(args: SynthArgs) -> anyhow::Result<ExitStatus> {
    super::init_threads(args.threads)?;
    let plan = SynthPlan::load(&args.plan)?;
    let start = std::time::Instant::now();
    let bar = ProgressBar::new(plan.captures().len() as u64);
    bar.set_style(ProgressStyle::with_template("{spinner} scenes {pos}/{len} [{elapsed_precise}] {msg}").context("progress template")?);
    let mode = match (args.episodes_only, args.captures_only) {
        (true, _) => vln::synth::dataset::Outputs::Episodes,
        (_, true) => vln::synth::dataset::Outputs::Captures,
        _ => vln::synth::dataset::Outputs::Both,
    };
    let report = synthesize(&plan, &args.out, mode, &|scene| {
        bar.set_message(scene.to_string());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    outln!(
        "synth: {} scene captures ({} lattice nodes), {} episodes files ({} episodes) under {} in {:.1} s",
        report.captures.len(),
        report.lattice_nodes,
        report.episode_files.len(),
        report.episodes,
        args.out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitStatus::Success)
}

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
    let meshes = if args.no_meshes || args.episodes_only {
        Vec::new()
    } else {
        let dir = args.meshes.clone().unwrap_or_else(|| args.out.join("scenes"));
        vln::synth::dataset::write_meshes(&plan, &dir)?
    };
    outln!(
        "synth: {} scene captures ({} lattice nodes), {} scene meshes, {} episodes files ({} episodes) under {} in {:.1} s",
        report.captures.len(),
        report.lattice_nodes,
        meshes.len(),
        report.episode_files.len(),
        report.episodes,
        args.out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitStatus::Success)
}

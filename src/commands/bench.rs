use super::ExitStatus;
use crate::cli::BenchCommand;
use std::time::Instant;
use vln::format::capture::SceneCapture;
use vln::format::cubemap::Channels;

pub fn bench(cmd: BenchCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        BenchCommand::Synth { plan, out } => {
            let threads = super::init_threads(None)?;
            let plan = vln::synth::plan::SynthPlan::load(&plan)?;
            let start = Instant::now();
            let report = vln::synth::dataset::synthesize(&plan, &out, vln::synth::dataset::Outputs::Both, &|_| {})?;
            let secs = start.elapsed().as_secs_f64();
            let capture_bytes: u64 = report.captures.iter().map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)).sum();
            let episode_bytes: u64 = report.episode_files.iter().map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)).sum();
            outln!("| figure | value |\n|---|---|");
            outln!("| threads | {threads} |");
            outln!("| synth wall time | {secs:.1} s |");
            outln!("| scene captures | {} ({:.1} MB) |", report.captures.len(), capture_bytes as f64 / 1e6);
            outln!("| lattice nodes | {} |", report.lattice_nodes);
            outln!("| bytes per lattice node | {:.0} |", capture_bytes as f64 / report.lattice_nodes.max(1) as f64);
            outln!("| episodes | {} in {} files ({:.2} MB) |", report.episodes, report.episode_files.len(), episode_bytes as f64 / 1e6);
            outln!("| lattice nodes per second | {:.1} |", report.lattice_nodes as f64 / secs);
        }
        BenchCommand::Views { capture, samples } => {
            let open_start = Instant::now();
            let c = SceneCapture::open(&capture)?;
            let open_ms = open_start.elapsed().as_secs_f64() * 1e3;
            let n = c.node_count();
            let mut cube_ms = Vec::new();
            let mut view_ms = Vec::new();
            let mut chunks = 0;
            for i in 0..samples {
                // A fixed, spread-out sequence of nodes and headings (no rng needed).
                let node = (i * 7919) % n;
                let heading = ((i * 15) % 360) as f64;
                let t0 = Instant::now();
                let (cube, read) = c.cube_with_stats(node)?;
                let t1 = Instant::now();
                let _rgb = c.view_from_cube(&cube, heading.to_radians(), Channels::Rgb);
                let _depth = c.view_from_cube(&cube, heading.to_radians(), Channels::Depth);
                let t2 = Instant::now();
                chunks += read;
                cube_ms.push((t1 - t0).as_secs_f64() * 1e3);
                view_ms.push((t2 - t0).as_secs_f64() * 1e3);
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            outln!("| figure | value |\n|---|---|");
            outln!("| capture | {} ({n} nodes) |", capture.display());
            outln!("| open (summary, metadata, maps) | {open_ms:.1} ms |");
            outln!("| decode one node's cube (median) | {:.2} ms |", med(&mut cube_ms));
            outln!("| fetch one RGB + depth view by (node, heading) (median) | {:.2} ms |", med(&mut view_ms));
            outln!("| chunks read per fetch | {:.2} |", chunks as f64 / samples as f64);
        }
        BenchCommand::Eval { configs, threads } => {
            outln!("| config | agent | episodes | threads | wall s | episodes/s | rows (split: SR, SPL) |\n|---|---|---:|---:|---:|---:|---|");
            for path in configs {
                let cfg = vln::run::EvalConfig::load(&path)?;
                let dir = tempfile_dir()?;
                let opts = vln::run::eval::RunOptions { threads, out: Some(dir.clone()), ..Default::default() };
                let o = vln::run::eval::run_eval(&cfg, &opts, &vln::run::progress::Silent)?;
                let s = &o.summary;
                let rows: Vec<String> = s.rows.iter().map(|r| format!("{} {}{}: {:.1}, {:.1}", r.dataset, r.split, r.language.as_ref().map(|l| format!(" {l}")).unwrap_or_default(), 100.0 * r.summary.sr, 100.0 * r.summary.spl)).collect();
                outln!("| {} | {} | {} | {} | {:.2} | {:.1} | {} |", path.display(), s.agent, s.episodes_run, s.threads, s.wall_seconds, s.episodes_per_second, rows.join("; "));
                let _ = std::fs::remove_dir_all(&dir);
            }
        }
        BenchCommand::Render { cubes, size } => {
            let (count, secs, mrays) = vln::synth::render::bench_rays(cubes, size);
            outln!("{count} cubes of 6 x {size}^2 in {secs:.2} s on one thread: {mrays:.2} M rays/s (best of 3)");
        }
        BenchCommand::Encoders { models, batches, iters, threads, ort_library } => {
            let mut opts = vln::models::runtime::RuntimeOptions { library: ort_library, ..Default::default() };
            if let Some(t) = threads {
                opts.threads = t;
            }
            let rows = vln::models::check::bench_encoders(&models, &opts, &batches, iters)?;
            outln!("| model | batch | intra-op threads | ms/call | ms/view |\n|---|---:|---:|---:|---:|");
            for r in rows {
                outln!("| {} | {} | {} | {:.2} | {:.2} |", r.model, r.batch, r.threads, r.ms_per_call, r.ms_per_view);
            }
        }
    }
    Ok(ExitStatus::Success)
}

/// A scratch directory under target/ for benchmark runs (removed afterwards).
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    Ok(vln::run::folder::create_unique(std::path::Path::new("target/bench-runs"), &vln::run::eval::utc_stamp())?)
}

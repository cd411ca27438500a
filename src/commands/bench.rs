use super::ExitStatus;
use crate::cli::BenchCommand;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vln::format::capture::SceneCapture;
use vln::format::cubemap::Channels;
use vln::nav::exact::ExactGeodesic;
use vln::nav::geodesic::DistanceField;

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
        BenchCommand::Observe { capture, plan, samples } => {
            use vln::env::PoseRenderer as _;
            let c = SceneCapture::open(&capture)?;
            let synth_plan = vln::synth::plan::SynthPlan::load(&plan)?;
            let exact = vln::synth::exact::SynthPoseRenderer::for_capture(&c, &synth_plan, &plan)?;
            let n = c.node_count();
            let (mut lattice_ms, mut exact_ms) = (Vec::new(), Vec::new());
            for i in 0..samples {
                // Off-lattice poses: a node moved 0.17 m (about the mean snap distance), fixed sequence.
                let node = (i * 7919) % n;
                let a = (i * 37 % 360) as f64;
                let p = c.header.lattice.nodes[node].position;
                let pos = [p[0] + 0.17 * a.to_radians().cos(), p[1], p[2] + 0.17 * a.to_radians().sin()];
                let heading = ((i * 15) % 360) as f64;
                let t0 = Instant::now();
                let (near, _) = c.nearest_node(pos).unwrap_or((node, 0.0));
                let cube = c.cube(near)?;
                for v in 0..12 {
                    let h = (heading - 30.0 * v as f64).to_radians();
                    std::hint::black_box((c.view_from_cube(&cube, h, Channels::Rgb), c.view_from_cube(&cube, h, Channels::Depth)));
                }
                let t1 = Instant::now();
                for v in 0..12 {
                    let h = (heading - 30.0 * v as f64).to_radians();
                    std::hint::black_box((exact.view(pos, h, Channels::Rgb), exact.view(pos, h, Channels::Depth)));
                }
                let t2 = Instant::now();
                lattice_ms.push((t1 - t0).as_secs_f64() * 1e3);
                exact_ms.push((t2 - t1).as_secs_f64() * 1e3);
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let (l, e) = (med(&mut lattice_ms), med(&mut exact_ms));
            let p = c.profile();
            outln!("| figure | value |\n|---|---|");
            outln!("| capture | {} ({n} nodes, {} px faces) |", capture.display(), c.header.lattice.face_size);
            outln!("| panorama | 12 views, RGB {}x{} + depth {}x{} each |", p.rgb_width, p.rgb_height, p.depth_width, p.depth_height);
            outln!("| lattice: decode the nearest node's cube, reproject 12 view pairs (median) | {l:.1} ms |");
            outln!("| exact: render 12 view pairs at the pose, {} rayon threads (median) | {e:.1} ms |", rayon::current_num_threads());
            outln!("| exact / lattice | {:.1}x |", e / l);
        }
        BenchCommand::Eval { configs, threads } => {
            outln!("| config | agent | episodes | threads | models on | wall s | episodes/s | rows (split: SR, SPL) |\n|---|---|---:|---:|---|---:|---:|---|");
            for path in configs {
                let cfg = vln::run::EvalConfig::load(&path)?;
                let dir = tempfile_dir()?;
                let opts = vln::run::eval::RunOptions { threads, out: Some(dir.clone()), ..Default::default() };
                let o = vln::run::eval::run_eval(&cfg, &opts, &vln::run::progress::Silent)?;
                let s = &o.summary;
                let rows: Vec<String> = s.rows.iter().map(|r| format!("{} {}{}: {:.1}, {:.1}", r.dataset, r.split, r.language.as_ref().map(|l| format!(" {l}")).unwrap_or_default(), 100.0 * r.summary.sr, 100.0 * r.summary.spl)).collect();
                let on = s.runtime.as_ref().map_or("-", |r| r.execution_provider.as_str());
                outln!("| {} | {} | {} | {} | {on} | {:.2} | {:.1} | {} |", path.display(), s.agent, s.episodes_run, s.threads, s.wall_seconds, s.episodes_per_second, rows.join("; "));
                let _ = std::fs::remove_dir_all(&dir);
            }
        }
        BenchCommand::Monovln { config, threads, limit } => monovln(&config, threads, limit)?,
        BenchCommand::Grid => {
            for line in vln::maps::grid_bench::measure() {
                outln!("{line}");
            }
        }
        BenchCommand::Record { plan, scene, reference, out, nodes, subdivide, settings, threads } => {
            super::record::bench(&plan, &scene, reference.as_deref(), &out, nodes, &subdivide, &settings, threads)?;
        }
        BenchCommand::Render { cubes, size } => {
            let (count, secs, mrays) = vln::synth::render::bench_rays(cubes, size);
            outln!("{count} cubes of 6 x {size}^2 in {secs:.2} s on one thread: {mrays:.2} M rays/s (best of 3)");
        }
        BenchCommand::Geodesic { episodes, scenes, points, seed, list, threads } => {
            let threads = super::init_threads(threads)?;
            geodesic(&episodes, scenes.as_deref(), points, seed, list, threads)?;
        }
        BenchCommand::Encoders { models, batches, iters, threads, ort_library, device } => {
            let device = vln::models::Device::parse(&device).unwrap_or_default();
            let mut opts = vln::models::runtime::RuntimeOptions { library: ort_library, device, ..Default::default() };
            if let Some(t) = threads {
                opts.threads = t;
            }
            let rows = vln::models::check::bench_encoders(&models, &opts, &vln::agents::registry::contracts(), &batches, iters)?;
            outln!("| model | batch | execution provider | intra-op threads | ms/call | ms/view |\n|---|---:|---|---:|---:|---:|");
            for r in rows {
                outln!("| {} | {} | {} | {} | {:.2} | {:.2} |", r.model, r.batch, device.execution_provider(), r.threads, r.ms_per_call, r.ms_per_view);
            }
        }
    }
    Ok(ExitStatus::Success)
}

/// A scratch directory under target/ for benchmark runs (removed afterwards).
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    Ok(vln::run::folder::create_unique(std::path::Path::new("target/bench-runs"), &vln::run::eval::utc_stamp())?)
}

/// The episodes files `vln bench geodesic` measures by default: every bundled one.
const BUNDLED_EPISODES: [&str; 4] = ["episodes/r2r-ce/val_seen.mcap", "episodes/r2r-ce/val_unseen.mcap", "episodes/r2r-ce/train.mcap", "episodes/rxr-ce/val_unseen.mcap"];

/// One episode's start-goal distances and the corners its exact path turns at.
struct EpisodeMeasure {
    label: String,
    field: f64,
    info: f64,
    exact: f64,
    corners: usize,
    /// Length of the field's `path_from` polyline.
    path_len: f64,
}

/// One distance measured against the exact one.
struct Compared {
    label: String,
    exact: f64,
    got: f64,
}

impl Compared {
    fn rel(&self) -> f64 {
        (self.got - self.exact) / self.exact
    }
}

/// Mean and extremes of the relative errors, signed and absolute, as table rows.
fn error_rows(what: &str, v: &[Compared]) -> std::io::Result<()> {
    let errs: Vec<f64> = v.iter().map(Compared::rel).filter(|e| e.is_finite()).collect();
    if errs.is_empty() {
        outln!("| {what}: compared | 0 |");
        return Ok(());
    }
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let mean_abs = errs.iter().map(|e| e.abs()).sum::<f64>() / n;
    let lo = errs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = errs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let over = errs.iter().filter(|e| e.abs() > 0.01).count();
    let longer = errs.iter().filter(|&&e| e > 1e-9).count();
    let shorter = errs.iter().filter(|&&e| e < -1e-9).count();
    outln!("| {what}: compared | {} (longer than exact {longer}, shorter {shorter}, infinite {}) |", errs.len(), v.len() - errs.len());
    outln!("| {what}: mean signed / mean absolute error | {:+.3} % / {:.3} % |", 100.0 * mean, 100.0 * mean_abs);
    outln!("| {what}: most short / most long | {:+.3} % / {:+.3} % |", 100.0 * lo, 100.0 * hi);
    outln!("| {what}: max absolute error; share above 1 % | {:.3} %; {over} of {} |", 100.0 * lo.abs().max(hi.abs()), errs.len());
    Ok(())
}

fn worst_rows(what: &str, v: &[Compared], k: usize) -> std::io::Result<()> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[b].rel().abs().total_cmp(&v[a].rel().abs()).then(a.cmp(&b)));
    outln!("\n{what}: the {k} largest errors\n\n| episode | exact m | measured m | error |\n|---|---:|---:|---:|");
    for &i in idx.iter().take(k) {
        let c = &v[i];
        outln!("| {} | {:.4} | {:.4} | {:+.3} % |", c.label, c.exact, c.got, 100.0 * c.rel());
    }
    Ok(())
}

/// A uniformly random point of a random free cell (strictly inside it).
fn random_free_point(map: &vln::nav::NavMap, free: &[usize], rng: &mut rand_chacha::ChaCha8Rng) -> vln::geometry::Point3 {
    use rand::Rng;
    let i = free[rng.random_range(0..free.len())];
    let [x0, z0] = [map.origin[0] + (i % map.width) as f64 * map.resolution, map.origin[1] + (i / map.width) as f64 * map.resolution];
    let (u, w): (f64, f64) = (rng.random_range(0.001..0.999), rng.random_range(0.001..0.999));
    [x0 + u * map.resolution, map.floor_y, z0 + w * map.resolution]
}

/// An independent check of an exact path through the map's own point test: every leg sampled
/// at 1/64 cell, each sample navigable or within 1e-9 m of a navigable point (legs may run
/// along cell edges, which the half-open cells leave on their blocked side).
fn path_in_free_space(map: &vln::nav::NavMap, path: &[[f64; 2]]) -> bool {
    const E: f64 = 1e-9;
    path.windows(2).all(|w| {
        let n = (((w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]) / map.resolution * 64.0).ceil() as usize).max(1);
        (1..n).all(|i| {
            let t = i as f64 / n as f64;
            let (x, z) = (w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1]));
            [(-E, -E), (E, -E), (-E, E), (E, E)].iter().any(|&(dx, dz)| map.is_navigable_xz(x + dx, z + dz))
        })
    })
}

/// `vln bench geodesic`: every episode's start-goal distance from the fast-marching field (and
/// from `info.geodesic_distance`) against the exact shortest path, plus random points.
fn geodesic(files: &[PathBuf], scenes: Option<&Path>, points: usize, seed: u64, list: bool, threads: usize) -> anyhow::Result<()> {
    use rand::SeedableRng;
    let t_all = Instant::now();
    let files: Vec<PathBuf> = if files.is_empty() { BUNDLED_EPISODES.iter().map(PathBuf::from).collect() } else { files.to_vec() };
    // Open every capture the episodes name, once.
    let mut captures: BTreeMap<PathBuf, SceneCapture> = BTreeMap::new();
    // (file label, episode, capture path)
    let mut tasks = Vec::new();
    let mut total = 0;
    let mut files_labels = Vec::new();
    for f in &files {
        let set = vln::format::episodes::EpisodeSet::read(f)?;
        let dir = scenes.map(Path::to_path_buf).unwrap_or_else(|| vln::format::validate::default_scenes_dir(f));
        let label = format!("{} {}", set.info.dataset, set.info.split);
        files_labels.push(label.clone());
        for ep in set.episodes {
            total += 1;
            let cap = vln::format::validate::capture_for(&dir, &ep.scene_id, &set.info.profile.name);
            if !captures.contains_key(&cap) {
                captures.insert(cap.clone(), SceneCapture::open(&cap)?);
            }
            tasks.push((label.clone(), ep, cap));
        }
    }
    // One exact visibility graph per floor map of each capture.
    let t_build = Instant::now();
    let mut graphs: BTreeMap<(PathBuf, usize), ExactGeodesic> = BTreeMap::new();
    let mut map_rows = Vec::new();
    for (path, cap) in &captures {
        for (k, map) in cap.header.navmaps.iter().enumerate() {
            let t = Instant::now();
            let g = ExactGeodesic::new(map);
            map_rows.push(format!(
                "| {} floor {} | {}x{} | {} | {} | {} | {:.2} |",
                path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                map.floor,
                map.width,
                map.height,
                map.free_count(),
                g.corner_count(),
                g.edge_count(),
                t.elapsed().as_secs_f64()
            ));
            graphs.insert((path.clone(), k), g);
        }
    }
    let build_s = t_build.elapsed().as_secs_f64();
    let map_index = |cap: &SceneCapture, p: vln::geometry::Point3| -> Option<usize> {
        let m = cap.navmap_at(p)?;
        cap.header.navmaps.iter().position(|n| std::ptr::eq(n, m))
    };
    // Per episode: (field, info, exact) or why it was skipped.
    let t_eps = Instant::now();
    let results: Vec<Result<EpisodeMeasure, String>> = tasks
        .par_iter()
        .map(|(label, ep, cap_path)| {
            let name = format!("{label} #{}", ep.episode_id);
            let cap = &captures[cap_path];
            let goal = ep.goal().ok_or_else(|| format!("{name}: no goal"))?.position;
            let k = map_index(cap, ep.start_position).ok_or_else(|| format!("{name}: no map"))?;
            let map = &cap.header.navmaps[k];
            if !map.is_navigable(ep.start_position) || !map.is_navigable(goal) {
                return Err(format!("{name}: start or goal not navigable"));
            }
            let field = DistanceField::from_goal(map, goal).map_err(|e| format!("{name}: {e}"))?;
            let fd = field.distance(ep.start_position);
            // The polyline the synthesiser writes reference paths from.
            let pd: f64 = field.path_from(ep.start_position).map_or(f64::INFINITY, |p| p.windows(2).map(|w| vln::geometry::distance_xz(w[0], w[1])).sum());
            let ef = graphs[&(cap_path.clone(), k)].from_goal(goal).ok_or_else(|| format!("{name}: goal outside the region"))?;
            let exact = ef.distance(ep.start_position).ok_or_else(|| format!("{name}: no exact path"))?;
            let path = ef.path(ep.start_position).unwrap_or_default();
            let len: f64 = path.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
            if (len - exact).abs() > 1e-6 * exact.max(1.0) || !path_in_free_space(map, &path) {
                return Err(format!("{name}: exact path failed its check ({len} m vs {exact} m)"));
            }
            Ok(EpisodeMeasure { label: name, field: fd, info: ep.info.geodesic_distance, exact, corners: path.len() - 2, path_len: pd })
        })
        .collect();
    let eps_s = t_eps.elapsed().as_secs_f64();
    let mut field_cmp = Vec::new();
    let mut info_cmp = Vec::new();
    let mut skipped = Vec::new();
    let mut bend_counts = Vec::new();
    let mut path_cmp = Vec::new();
    for r in results {
        match r {
            Ok(EpisodeMeasure { label, field: fd, info, exact, corners: bends, path_len: pd }) => {
                path_cmp.push(Compared { label: label.clone(), exact, got: pd });
                field_cmp.push(Compared { label: label.clone(), exact, got: fd });
                bend_counts.push(bends);
                info_cmp.push(Compared { label, exact, got: info });
            }
            Err(why) => skipped.push(why),
        }
    }
    // Random points: per map, one random goal and `points` random navigable points.
    let t_pts = Instant::now();
    let keys: Vec<&(PathBuf, usize)> = graphs.keys().collect();
    let point_cmp: Vec<Compared> = keys
        .par_iter()
        .flat_map_iter(|key| {
            let (path, k) = key;
            let map = &captures[path].header.navmaps[*k];
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(vln::synth::plan::derive_seed(seed, &format!("{name}/{k}")));
            let free: Vec<usize> = (0..map.cells.len()).filter(|&i| map.cells[i] != 0).collect();
            let mut out = Vec::new();
            if free.is_empty() || points == 0 {
                return out.into_iter();
            }
            let goal = random_free_point(map, &free, &mut rng);
            let (Ok(field), Some(exact)) = (DistanceField::from_goal(map, goal), graphs[*key].from_goal(goal)) else { return out.into_iter() };
            for i in 0..points {
                let p = random_free_point(map, &free, &mut rng);
                if let Some(e) = exact.distance(p) {
                    if e > 0.0 {
                        out.push(Compared { label: format!("{name} point {i}"), exact: e, got: field.distance(p) });
                    }
                }
            }
            out.into_iter()
        })
        .collect();
    let pts_s = t_pts.elapsed().as_secs_f64();

    outln!("Exact reference: Euclidean shortest path in the union of closed navigable cell squares (diagonal-only contacts closed), by visibility graph over the reflex corners.\n");
    outln!("| map | cells | free | reflex corners | visibility edges | build s |\n|---|---|---:|---:|---:|---:|");
    for r in &map_rows {
        outln!("{r}");
    }
    outln!("\n| figure | value |\n|---|---|");
    outln!("| threads | {threads} |");
    outln!("| episodes files | {} |", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", "));
    outln!("| episodes compared | {} of {total} |", field_cmp.len());
    error_rows("field, start to goal", &field_cmp)?;
    for f in &files_labels {
        let sub: Vec<&Compared> = field_cmp.iter().filter(|c| c.label.starts_with(&format!("{f} #"))).collect();
        let errs: Vec<f64> = sub.iter().map(|c| c.rel()).collect();
        if !errs.is_empty() {
            let mean = errs.iter().sum::<f64>() / errs.len() as f64;
            let hi = errs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lo = errs.iter().copied().fold(f64::INFINITY, f64::min);
            outln!("| field, {f} ({} episodes): mean signed / most short / most long | {:+.3} % / {:+.3} % / {:+.3} % |", errs.len(), 100.0 * mean, 100.0 * lo, 100.0 * hi);
        }
    }
    error_rows("info.geodesic_distance", &info_cmp)?;
    error_rows("length of the field's path_from(start) polyline", &path_cmp)?;
    error_rows(&format!("field at random points ({points} per map, one random goal each)"), &point_cmp)?;
    outln!("| time: exact graphs / episodes (field + exact) / random points / total | {build_s:.2} s / {eps_s:.2} s / {pts_s:.2} s / {:.2} s |", t_all.elapsed().as_secs_f64());
    worst_rows("Field vs exact", &field_cmp, 5)?;
    worst_rows("info.geodesic_distance vs exact", &info_cmp, 5)?;
    worst_rows("Field vs exact at random points", &point_cmp, 5)?;
    if list {
        outln!("\nEvery episode\n\n| episode | exact m | corners on the exact path | field m | info m | field error |\n|---|---:|---:|---:|---:|---:|");
        for ((f, i), b) in field_cmp.iter().zip(&info_cmp).zip(&bend_counts) {
            outln!("| {} | {:.4} | {b} | {:.4} | {:.4} | {:+.3} % |", f.label, f.exact, f.got, i.got, 100.0 * f.rel());
        }
    }
    if !skipped.is_empty() {
        outln!("\nSkipped: {}", skipped.join("; "));
    }
    Ok(())
}

/// Table 6 from a run's `agent_stats.timings` (seconds per plan; a UAP re-plan is a plan).
fn monovln(config: &Path, threads: Option<usize>, limit: Option<usize>) -> anyhow::Result<()> {
    let cfg = vln::run::EvalConfig::load(config)?;
    let dir = tempfile_dir()?;
    let opts = vln::run::eval::RunOptions { threads, limit, out: Some(dir.clone()), ..Default::default() };
    let o = vln::run::eval::run_eval(&cfg, &opts, &vln::run::progress::Silent)?;
    let _ = std::fs::remove_dir_all(&dir);
    let s = &o.summary;
    let t = &s.agent_stats["timings"];
    if s.agent != "monovln" || t.is_null() {
        anyhow::bail!("{}: agent `{}` is not monovln (no monoVLN timings)", config.display(), s.agent);
    }
    let ms = |k: &str| t["seconds_per_plan"][k].as_f64().unwrap_or(0.0) * 1e3;
    let (b, w, v, p) = (ms("backbone"), ms("waypoint"), ms("view"), ms("planner"));
    let on = s.runtime.as_ref().map_or("-", |r| r.execution_provider.as_str());
    outln!("| where | backbone | waypoint | view | planner | total |\n|---|---:|---:|---:|---:|---:|");
    outln!("| this machine ({} threads, {on}; {} plans over {} episodes) | {b:.0} ms | {w:.0} ms | {v:.0} ms | {p:.1} ms | {:.0} ms |", s.threads, t["plans"], s.episodes_run, b + w + v + p);
    if let Ok(papers) = vln::report::paper::load_dir(&vln::report::paper::default_dir()) {
        if let Some(table) = vln::report::paper::find_paper(&papers, "monovln").ok().and_then(|p| vln::report::paper::find_table(p, "6").ok()) {
            for r in &table.rows {
                let g = |m: &str| r.value("all", m).map_or("–".to_string(), |x| format!("{x:.0} ms"));
                outln!("| paper: {} | {} | {} | {} | {} | {} |", r.method, g("backbone_ms"), g("waypoint_ms"), g("view_ms"), g("planner_ms"), g("total_ms"));
            }
        }
    }
    let f = &t["field_per_episode"];
    outln!("\nfeature field at the end of an episode: at most {} points, {:.1} MB (mean {:.1} MB); models {}", f["points_max"], f["bytes_max"].as_f64().unwrap_or(0.0) / 1e6, f["bytes_mean"].as_f64().unwrap_or(0.0) / 1e6, s.agent_stats["models"].as_str().unwrap_or("-"));
    Ok(())
}


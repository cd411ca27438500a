use super::ExitStatus;
use crate::cli::{RecordArgs, RecordSettings};
use anyhow::Context;
use std::path::{Path, PathBuf};
use vln::format::capture::SceneCapture;
use vln::record::{compare, RecordOptions, RecordReport};

/// Say on stderr where colours came from when some triangles have no texture to read.
fn colour_note(mesh: &Path, r: &RecordReport) {
    let c = r.colours;
    let untextured = c.vertex_colours + c.material_colour + c.default_grey;
    if untextured > 0 {
        let mut parts = vec![format!("{} coloured by their vertex colours (glTF COLOR_0, PLY red/green/blue)", c.vertex_colours), format!("{} by their material's base colour", c.material_colour)];
        if c.default_grey > 0 {
            parts.push(format!("{} drawn in the default grey ({}/255: the PLY has no vertex colours)", c.default_grey, (vln::record::mesh::DEFAULT_GREY[0] * 255.0 + 0.5) as u8));
        }
        errln!("record: {}: {} of {} triangles have no base colour texture with texture coordinates: {}", mesh.display(), untextured, r.triangles, parts.join(", "));
    }
}

pub fn record(args: RecordArgs) -> anyhow::Result<ExitStatus> {
    super::init_threads(args.threads)?;
    if let Some(dir) = &args.from_folder {
        let t = std::time::Instant::now();
        let r = vln::record::folder::pack(dir, &args.out)?;
        outln!(
            "record: {} -> {}: scene {}, {} floor(s), {} viewpoints ({}), {} lattice nodes in {:.1} s",
            dir.display(),
            args.out.display(),
            r.scene_id,
            r.floors,
            r.viewpoints,
            if r.graph_from_maps { "graph built from the maps" } else { "graph from the folder" },
            r.lattice_nodes,
            t.elapsed().as_secs_f64()
        );
        if let Some(reference) = &args.reference {
            compare_with(reference, &args.out)?;
        }
        return Ok(ExitStatus::Success);
    }
    // clap's input group makes one of --mesh and --from-folder present.
    let mesh = args.mesh.as_ref().context("--mesh or --from-folder is required")?;
    let scene_id = match &args.scene_id {
        Some(s) => s.clone(),
        None => mesh.file_stem().map(|s| s.to_string_lossy().into_owned()).context("--mesh has no file name")?,
    };
    let o = args.settings.options(&scene_id);
    let r = vln::record::record(mesh, &args.out, &o)?;
    colour_note(mesh, &r);
    outln!(
        "record: {} -> {}: {} triangles, {} floor(s), {} viewpoints, {} lattice nodes in {:.1} s ({:.2} nodes/s; load {:.1} s, navigability {:.1} s)",
        mesh.display(),
        args.out.display(),
        r.triangles,
        r.floors,
        r.viewpoints,
        r.lattice_nodes,
        r.render_s,
        r.nodes_per_s,
        r.load_s,
        r.navigability_s
    );
    if let Some(reference) = &args.reference {
        compare_with(reference, &args.out)?;
    }
    Ok(ExitStatus::Success)
}

/// `--reference`: the written capture against another of the same scene, every common node.
fn compare_with(reference: &Path, written: &Path) -> anyhow::Result<()> {
    let a = compare::compare(&SceneCapture::open(reference)?, &SceneCapture::open(written)?, 2, 0)?;
    outln!("record: against {}: {a}", reference.display());
    Ok(())
}

#[derive(serde::Serialize)]
struct BenchRow {
    subdivide: u32,
    mesh: PathBuf,
    capture: PathBuf,
    record: RecordReport,
    agreement: compare::Agreement,
}

#[allow(clippy::too_many_arguments)]
pub fn bench(plan: &Path, scene: &str, reference: Option<&Path>, out: &Path, nodes: usize, subdivide: &[u32], settings: &RecordSettings, threads: Option<usize>) -> anyhow::Result<ExitStatus> {
    let threads = super::init_threads(threads)?;
    let plan = vln::synth::plan::SynthPlan::load(plan)?;
    let profile = settings.dataset.profile();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let reference = match reference {
        Some(r) => r.to_path_buf(),
        None => {
            let path = out.join(format!("{scene}.{}.synth.mcap", profile.name));
            let t = std::time::Instant::now();
            let built = vln::synth::dataset::build_scene(&plan, scene, &profile)?;
            vln::synth::dataset::write_capture(&built, &path)?;
            let s = t.elapsed().as_secs_f64();
            outln!("bench record: synthetic capture {} ({} nodes) in {s:.1} s ({:.2} nodes/s)", path.display(), built.header.lattice.nodes.len(), built.header.lattice.nodes.len() as f64 / s);
            path
        }
    };
    let ref_capture = SceneCapture::open(&reference)?;
    if ref_capture.scene_id() != scene || ref_capture.profile() != &profile {
        anyhow::bail!("{} is scene {} with profile {}, not {scene} with {}", reference.display(), ref_capture.scene_id(), ref_capture.profile().name, profile.name);
    }
    // Record with the capture's own settings, so the two can be compared node for node.
    let mut o: RecordOptions = settings.options(scene);
    o.navmap_resolution = ref_capture.header.meta.navmap_resolution;
    o.lattice_spacing = ref_capture.header.lattice.spacing;
    o.face_size = ref_capture.header.lattice.face_size;
    let renderer = vln::synth::render::RenderScene::new(&vln::synth::dataset::plan_layout(&plan, scene));
    let mut rows = Vec::new();
    for &k in subdivide {
        let suffix = if k <= 1 { String::new() } else { format!(".x{k}") };
        let mesh = out.join(format!("{scene}{suffix}.glb"));
        vln::synth::mesh::write_glb(&renderer, &mesh, k)?;
        let capture = out.join(format!("{scene}{suffix}.{}.mcap", profile.name));
        let r = vln::record::record(&mesh, &capture, &o)?;
        let a = compare::compare(&ref_capture, &SceneCapture::open(&capture)?, 2, nodes)?;
        outln!(
            "bench record: {} ({} triangles, {} threads): {} nodes in {:.1} s = {:.2} nodes/s (load {:.2} s, navigability {:.2} s); {a}",
            mesh.display(),
            r.triangles,
            threads,
            r.lattice_nodes,
            r.render_s,
            r.nodes_per_s,
            r.load_s,
            r.navigability_s
        );
        rows.push(BenchRow { subdivide: k, mesh, capture, record: r, agreement: a });
    }
    let report = out.join("report.json");
    std::fs::write(&report, serde_json::to_string_pretty(&serde_json::json!({ "scene": scene, "reference": reference, "threads": threads, "rows": rows }))?).with_context(|| format!("writing {}", report.display()))?;
    outln!("bench record: {}", report.display());
    Ok(ExitStatus::Success)
}

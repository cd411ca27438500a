use super::ExitStatus;
use anyhow::Context;
use crate::cli::EpisodesCommand;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use vln::format::capture::SceneCapture;
use vln::format::episodes::EpisodeSet;
use vln::format::manifest::Selection;
use vln::format::validate::{default_scenes_dir, file_kind, validate_capture, validate_episodes, FileKind};

pub fn episodes(cmd: EpisodesCommand) -> anyhow::Result<ExitStatus> {
    match cmd {
        EpisodesCommand::Info { path } => info(&path),
        EpisodesCommand::Validate { path, scenes, quick } => {
            let files = if path.is_dir() { mcap_files_under(&path)? } else { vec![path.clone()] };
            if files.is_empty() {
                anyhow::bail!("{}: no .mcap files under this folder", path.display());
            }
            let mut invalid = 0;
            for file in &files {
                match validate_one(file, scenes.as_deref(), quick) {
                    Ok(msg) => outln!("{msg}"),
                    Err(e) => {
                        invalid += 1;
                        errln!("invalid: {e}");
                    }
                }
            }
            if files.len() > 1 {
                outln!("{} of {} files valid", files.len() - invalid, files.len());
            }
            Ok(if invalid == 0 { ExitStatus::Success } else { ExitStatus::Failure })
        }
        EpisodesCommand::View { capture, node, heading, out } => view(&capture, node, heading, &out),
        EpisodesCommand::Verify { dir, write } => super::verify_manifest(&dir, Selection::Captures, write),
    }
}


/// Every `.mcap` under a folder, sorted.
fn mcap_files_under(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| d.display().to_string())? {
            let p = e.with_context(|| d.display().to_string())?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "mcap") {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Validate one episodes file or capture; the line to print when it is valid.
fn validate_one(path: &Path, scenes: Option<&Path>, quick: bool) -> Result<String, vln::format::FormatError> {
    match file_kind(path)? {
        FileKind::Capture => {
            let c = SceneCapture::open(path)?;
            let n = if quick { c.node_count() } else { validate_capture(&c)? };
            Ok(format!("{}: scene capture ok ({n} lattice nodes)", path.display()))
        }
        FileKind::Episodes => {
            let dir = scenes.map(Path::to_path_buf).unwrap_or_else(|| default_scenes_dir(path));
            validate_episodes(path, &dir, !quick).map(|(e, s)| format!("{}: {e} episodes over {s} scenes ok", path.display()))
        }
    }
}

fn info(path: &std::path::Path) -> anyhow::Result<ExitStatus> {
    match file_kind(path)? {
        FileKind::Capture => {
            let c = SceneCapture::open(path)?;
            let h = &c.header;
            let free: usize = h.navmaps.iter().map(|m| m.free_count()).sum();
            let res = h.meta.navmap_resolution;
            outln!("scene capture {}", path.display());
            outln!("  scene        {} ({})", h.meta.scene_id, h.meta.source);
            outln!("  profile      {} (hfov {} deg, rgb {}x{}, depth {}x{}, sensor height {} m)", h.meta.profile.name, h.meta.profile.hfov_deg, h.meta.profile.rgb_width, h.meta.profile.rgb_height, h.meta.profile.depth_width, h.meta.profile.depth_height, h.meta.profile.sensor_height);
            outln!("  floors       {}", h.meta.floors.len());
            outln!("  navigable    {:.1} m^2 at {} m cells (eroded by {} m)", free as f64 * res * res, res, h.meta.navmap_agent_radius);
            outln!("  nav graph    {} viewpoints, {} edges", h.graph.viewpoints.len(), h.graph.edges.len());
            outln!("  lattice      {} nodes at {} m, cube faces {}x{}", h.lattice.nodes.len(), h.lattice.spacing, h.lattice.face_size, h.lattice.face_size);
            let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
            outln!("  file         {:.1} MB ({:.0} bytes per lattice node)", bytes as f64 / 1e6, bytes as f64 / h.lattice.nodes.len().max(1) as f64);
        }
        FileKind::Episodes => {
            let set = EpisodeSet::read(path)?;
            let i = &set.info;
            outln!("episodes {}", path.display());
            outln!("  dataset      {} / {}", i.dataset, i.split);
            outln!("  profile      {}", i.profile.name);
            outln!("  source       {}", i.source);
            let mut per_scene: BTreeMap<&str, usize> = BTreeMap::new();
            let mut per_lang: BTreeMap<&str, usize> = BTreeMap::new();
            for e in &set.episodes {
                *per_scene.entry(&e.scene_id).or_default() += 1;
                *per_lang.entry(&e.instruction.language).or_default() += 1;
            }
            let trajectories: std::collections::BTreeSet<_> = set.episodes.iter().map(|e| &e.trajectory_id).collect();
            outln!("  episodes     {} ({} trajectories)", set.episodes.len(), trajectories.len());
            outln!("  scenes       {}", per_scene.iter().map(|(s, n)| format!("{s} ({n})")).collect::<Vec<_>>().join(", "));
            outln!("  languages    {}", per_lang.iter().map(|(s, n)| format!("{s} ({n})")).collect::<Vec<_>>().join(", "));
            let n = set.episodes.len().max(1) as f64;
            let mean_d = set.episodes.iter().map(|e| e.info.geodesic_distance).sum::<f64>() / n;
            let mean_words = set.episodes.iter().map(|e| e.instruction.instruction_text.split_whitespace().count()).sum::<usize>() as f64 / n;
            let mean_lm = set.episodes.iter().map(|e| e.landmarks.len()).sum::<usize>() as f64 / n;
            outln!("  geodesic     mean {mean_d:.2} m");
            outln!("  instructions mean {mean_words:.1} words, {mean_lm:.1} landmarks");
        }
    }
    Ok(ExitStatus::Success)
}

fn write_png(path: &std::path::Path, w: u32, h: u32, color: png::ColorType, data: &[u8]) -> anyhow::Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("{}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(data)?;
    Ok(())
}

fn view(capture: &std::path::Path, node: usize, heading_deg: f64, out: &std::path::Path) -> anyhow::Result<ExitStatus> {
    use vln::format::cubemap::Channels;
    let c = SceneCapture::open(capture)?;
    let cube = c.cube(node)?;
    let rgb = c.view_from_cube(&cube, heading_deg.to_radians(), Channels::Rgb);
    let depth = c.view_from_cube(&cube, heading_deg.to_radians(), Channels::Depth);
    let max = c.profile().max_depth as f32;
    let grey: Vec<u8> = depth.depth.iter().map(|d| (255.0 * (d / max).clamp(0.0, 1.0)) as u8).collect();
    let stem = out.display().to_string();
    write_png(std::path::Path::new(&format!("{stem}_rgb.png")), rgb.width, rgb.height, png::ColorType::Rgb, &rgb.rgb)?;
    write_png(std::path::Path::new(&format!("{stem}_depth.png")), depth.width, depth.height, png::ColorType::Grayscale, &grey)?;
    outln!("wrote {stem}_rgb.png and {stem}_depth.png (node {node}, heading {heading_deg} deg)");
    Ok(ExitStatus::Success)
}

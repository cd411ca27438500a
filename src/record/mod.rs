//! `vln record --mesh`: a scene capture from any scene mesh, without Habitat. The mesh is
//! read (`mesh`, `ply`), ray cast through a BVH (`raycast`), its navigability built like a navmesh
//! (`navigability`); the lattice, the navigation graph and the capture writer are the ones
//! `vln synth` uses (`synth::rasterize`, `format::capture`). `vln record --from-folder` packs
//! what another recorder (`scripts/record_habitat.py`) wrote into a capture with the same
//! writer (`folder`).

pub mod compare;
pub mod folder;
pub mod mesh;
pub mod navigability;
pub mod ply;
pub mod raycast;

use crate::format::capture::{CaptureWriter, Floor, Lattice, LatticeNode, SceneHeader, SceneMeta};
use crate::format::channels::FORMAT_VERSION;
use crate::format::FormatError;
use crate::nav::graph::NavGraph;
use crate::profile::SensorProfile;
use crate::synth::rasterize;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: not a readable glTF")]
    Gltf {
        path: PathBuf,
        #[source]
        source: gltf::Error,
    },
    #[error("{path}: not a readable PLY")]
    Ply {
        path: PathBuf,
        #[source]
        source: ply_rs_bw::parser::ParseError,
    },
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Mesh { path: PathBuf, reason: String },
    #[error("{path}: no walkable floor (no connected surface of at least {min_area} m² within {max_slope_deg} degrees of level with {agent_height} m of free height above it)")]
    NoWalkableFloor { path: PathBuf, min_area: f64, max_slope_deg: f64, agent_height: f64 },
    /// A recording folder (`vln record --from-folder`) that cannot be packed: the file and why.
    #[error("{path}: {reason}")]
    Recording { path: PathBuf, reason: String },
    #[error(transparent)]
    Format(#[from] FormatError),
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordOptions {
    pub scene_id: String,
    pub profile: SensorProfile,
    pub up: mesh::UpAxis,
    pub navmap_resolution: f64,
    pub lattice_spacing: f64,
    pub face_size: u32,
    pub max_climb: f64,
    pub max_slope_deg: f64,
    pub min_floor_area: f64,
}

impl RecordOptions {
    /// The settings `vln synth`'s default plan records with (5 cm maps, 0.5 m lattice, 256 px
    /// faces), for a profile.
    pub fn new(scene_id: &str, profile: SensorProfile) -> Self {
        Self { scene_id: scene_id.into(), profile, up: mesh::UpAxis::Y, navmap_resolution: 0.05, lattice_spacing: 0.5, face_size: 256, max_climb: 0.2, max_slope_deg: 45.0, min_floor_area: 2.0 }
    }

    fn nav_settings(&self) -> navigability::NavSettings {
        let mut s = navigability::NavSettings::new(self.navmap_resolution, self.profile.agent_radius, self.profile.agent_height);
        s.max_climb = self.max_climb;
        s.max_slope_deg = self.max_slope_deg;
        s.min_floor_area = self.min_floor_area;
        s
    }
}

/// What a recording did, for the command's report and the benchmark.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordReport {
    pub triangles: usize,
    pub colours: mesh::ColourSources,
    pub floors: usize,
    pub lattice_nodes: usize,
    pub viewpoints: usize,
    pub load_s: f64,
    pub navigability_s: f64,
    pub render_s: f64,
    /// Lattice nodes rendered and written per second.
    pub nodes_per_s: f64,
}

/// The navigation graph of every floor, one graph with viewpoints renumbered across floors.
fn graph_of_floors(maps: &[crate::nav::NavMap]) -> NavGraph {
    let mut out = NavGraph::default();
    for map in maps {
        let g = rasterize::nav_graph_of_map(map);
        let base = out.viewpoints.len();
        for mut v in g.viewpoints {
            v.id = format!("vp_{:03}", out.viewpoints.len());
            out.viewpoints.push(v);
        }
        out.edges.extend(g.edges.iter().map(|[a, b]| [a + base, b + base]));
    }
    out
}

/// Everything but the observations, from a loaded mesh.
pub fn build_header(caster: &raycast::Caster, path: &Path, o: &RecordOptions) -> Result<SceneHeader, RecordError> {
    let s = o.nav_settings();
    let maps = navigability::floor_maps(caster, &s);
    if maps.is_empty() {
        return Err(RecordError::NoWalkableFloor { path: path.into(), min_area: s.min_floor_area, max_slope_deg: s.max_slope_deg, agent_height: s.agent_height });
    }
    let graph = graph_of_floors(&maps);
    let nodes = maps.iter().flat_map(|m| rasterize::lattice(m, o.lattice_spacing).into_iter().map(move |position| LatticeNode { position, floor: m.floor })).collect();
    let (lo, hi) = caster.mesh.bounds();
    let meta = SceneMeta {
        format_version: FORMAT_VERSION,
        scene_id: o.scene_id.clone(),
        source: "vln-record".into(),
        generator: serde_json::json!({ "mesh": path.file_name().map(|f| f.to_string_lossy().into_owned()), "options": o, "navigability": s }),
        floors: maps.iter().map(|m| Floor { index: m.floor, y: m.floor_y }).collect(),
        bounds_min: lo.map(|c| c as f64),
        bounds_max: hi.map(|c| c as f64),
        profile: o.profile.clone(),
        navmap_resolution: o.navmap_resolution,
        navmap_agent_radius: o.profile.agent_radius,
    };
    Ok(SceneHeader { meta, navmaps: maps, graph, lattice: Lattice { spacing: o.lattice_spacing, grid_origin: [0.0, 0.0], face_size: o.face_size, nodes } })
}

/// Render every lattice node and write the capture, nodes in parallel batches written in
/// order (the file does not depend on the thread count).
pub fn write_capture(caster: &raycast::Caster, header: &SceneHeader, out: &Path) -> Result<(), RecordError> {
    let mut writer = CaptureWriter::create(out, header)?;
    let nodes = &header.lattice.nodes;
    let eye = header.meta.profile.sensor_height;
    let size = header.lattice.face_size;
    let batch = (rayon::current_num_threads() * 4).max(4);
    for start in (0..nodes.len()).step_by(batch) {
        let end = (start + batch).min(nodes.len());
        let cubes: Vec<_> = nodes[start..end].par_iter().map(|n| caster.render_cube([n.position[0], n.position[1] + eye, n.position[2]], size)).collect();
        for (k, cube) in cubes.iter().enumerate() {
            writer.write_node(start + k, cube)?;
        }
    }
    writer.finish()?;
    Ok(())
}

/// Record `mesh_path` into the capture `out`.
pub fn record(mesh_path: &Path, out: &Path, o: &RecordOptions) -> Result<RecordReport, RecordError> {
    let t0 = std::time::Instant::now();
    let m = mesh::load(mesh_path, o.up)?;
    let caster = raycast::Caster::new(&m, mesh_path)?;
    let load_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let header = build_header(&caster, mesh_path, o)?;
    let navigability_s = t1.elapsed().as_secs_f64();
    let t2 = std::time::Instant::now();
    write_capture(&caster, &header, out)?;
    let render_s = t2.elapsed().as_secs_f64();
    let n = header.lattice.nodes.len();
    Ok(RecordReport {
        triangles: caster.triangle_count(),
        colours: m.sources,
        floors: header.navmaps.len(),
        lattice_nodes: n,
        viewpoints: header.graph.viewpoints.len(),
        load_s,
        navigability_s,
        render_s,
        nodes_per_s: n as f64 / render_s.max(1e-9),
    })
}

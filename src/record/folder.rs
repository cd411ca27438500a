//! `vln record --from-folder`: pack a recording folder (what `scripts/record_habitat.py`
//! writes: `recording.json`, one `.npy` map per floor, one RGB and one depth `.npy` per
//! lattice node) into a scene capture with the capture writer every recorder uses. The folder
//! layout is docs/format.md's "Writing a recorder". Everything is checked before the capture
//! is created, so a bad folder writes nothing.

use super::{graph_of_floors, RecordError};
use crate::format::capture::{CaptureWriter, Floor, Lattice, SceneHeader, SceneMeta, MAX_FACE_SIZE};
use crate::format::channels::FORMAT_VERSION;
use crate::format::cubemap::{self, CubeFaces};
use crate::nav::graph::NavGraph;
use crate::nav::NavMap;
use crate::profile::SensorProfile;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The `format` tag and the version of the folder layout this vln reads.
pub const RECORDING_FORMAT: &str = "vln-recording";
pub const RECORDING_VERSION: u32 = 1;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FolderFloor {
    index: u32,
    y: f64,
    /// World (x, z) of cell (0, 0)'s outer corner.
    origin: [f64; 2],
    width: usize,
    height: usize,
    /// File name (in the folder) of a uint8 `.npy` of shape (height, width), 1 = navigable.
    navmap: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Recording {
    format: String,
    version: u32,
    scene_id: String,
    source: String,
    generator: serde_json::Value,
    profile: SensorProfile,
    bounds_min: [f64; 3],
    bounds_max: [f64; 3],
    navmap_resolution: f64,
    floors: Vec<FolderFloor>,
    /// Null: vln's rule (`synth::rasterize::nav_graph_of_map` per floor), as `vln record --mesh`.
    graph: Option<NavGraph>,
    lattice: Lattice,
    /// Sub-folder with `<k>.rgb.npy` (uint8, 6 x S x S x 3) and `<k>.depth.npy` (float32
    /// metres of z-depth, 6 x S x S; 0 or not finite = no surface), faces in the format's order.
    observations: String,
}

/// What a packing did, for the command's report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FolderReport {
    pub scene_id: String,
    pub floors: usize,
    pub lattice_nodes: usize,
    pub viewpoints: usize,
    /// True when the folder had no graph and vln's map rule built it.
    pub graph_from_maps: bool,
}

#[derive(Debug, PartialEq, Clone, Copy)]
enum Dtype {
    U8,
    F32,
}

impl Dtype {
    /// The data bytes of an array of this dtype and `shape`.
    fn data_bytes(self, shape: &[usize]) -> usize {
        let item = match self {
            Dtype::U8 => 1,
            Dtype::F32 => 4,
        };
        shape.iter().product::<usize>() * item
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> RecordError {
    RecordError::Recording { path: path.to_path_buf(), reason: reason.into() }
}

/// Parse a `.npy` header (npyz) and insist on C order, `dtype` and `shape`; the reader is left
/// at the first data byte.
fn npy_header(path: &Path, r: impl std::io::Read, dtype: Dtype, shape: &[usize]) -> Result<(), RecordError> {
    let h = npyz::NpyHeader::from_reader(r).map_err(|e| bad(path, format!("not a readable .npy file: {e}")))?;
    if h.order() != npyz::Order::C {
        return Err(bad(path, ".npy array is not in C order (fortran_order must be False)"));
    }
    let descr = match h.dtype() {
        npyz::DType::Plain(t) => t.to_string(),
        other => other.descr(),
    };
    let got = match descr.as_str() {
        "|u1" | "<u1" | "|b1" => Some(Dtype::U8),
        "<f4" => Some(Dtype::F32),
        _ => None,
    };
    let got_shape: Vec<usize> = h.shape().iter().map(|&d| d as usize).collect();
    if got != Some(dtype) || got_shape != shape {
        return Err(bad(path, format!("array is {descr} of shape {got_shape:?}, expected {dtype:?} of shape {shape:?}")));
    }
    Ok(())
}

/// Read a `.npy` and insist on its dtype and shape; returns the raw little-endian data.
fn read_npy(path: &Path, dtype: Dtype, shape: &[usize]) -> Result<Vec<u8>, RecordError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    let mut rest: &[u8] = &bytes;
    npy_header(path, &mut rest, dtype, shape)?;
    let n = dtype.data_bytes(shape);
    if rest.len() != n {
        return Err(bad(path, format!("{} data bytes, the shape needs {n}", rest.len())));
    }
    Ok(rest.to_vec())
}

/// Only the header of a `.npy` (to check every node file before writing anything), and that
/// the file's length is the header's plus the data the shape needs.
fn check_npy_header(path: &Path, dtype: Dtype, shape: &[usize]) -> Result<(), RecordError> {
    use std::io::Read;
    let read_err = |e: std::io::Error| bad(path, format!("cannot read: {e}"));
    let mut f = std::fs::File::open(path).map_err(read_err)?;
    let mut head = vec![0u8; 4096];
    let n = f.read(&mut head).map_err(read_err)?;
    let mut rest: &[u8] = &head[..n];
    npy_header(path, &mut rest, dtype, shape)?;
    let data_at = n - rest.len();
    let want = (data_at + dtype.data_bytes(shape)) as u64;
    let len = f.metadata().map_err(read_err)?.len();
    if len != want {
        return Err(bad(path, format!("file is {len} bytes, its header says {want}")));
    }
    Ok(())
}

struct Checked {
    header: SceneHeader,
    node_files: Vec<(PathBuf, PathBuf)>,
    graph_from_maps: bool,
}

fn check(dir: &Path) -> Result<Checked, RecordError> {
    let json_path = dir.join("recording.json");
    let text = std::fs::read_to_string(&json_path).map_err(|e| bad(&json_path, format!("cannot read: {e}")))?;
    let r: Recording = serde_json::from_str(&text).map_err(|e| bad(&json_path, format!("not a recording: {e}")))?;
    if r.format != RECORDING_FORMAT || r.version != RECORDING_VERSION {
        return Err(bad(&json_path, format!("format `{}` version {}: this vln reads `{RECORDING_FORMAT}` version {RECORDING_VERSION}", r.format, r.version)));
    }
    r.profile.check().map_err(|e| bad(&json_path, format!("profile: {e}")))?;
    let res = r.navmap_resolution;
    if !(res.is_finite() && res > 0.0 && res <= 0.05 + 1e-12) {
        return Err(bad(&json_path, format!("navmap_resolution {res} must be in (0, 0.05] m")));
    }
    if !r.bounds_min.iter().chain(&r.bounds_max).all(|v| v.is_finite()) {
        return Err(bad(&json_path, "bounds_min and bounds_max must be finite"));
    }
    if r.floors.is_empty() {
        return Err(bad(&json_path, "no floors"));
    }
    let mut navmaps = Vec::new();
    for (k, f) in r.floors.iter().enumerate() {
        let what = format!("floors[{k}]");
        if f.index as usize != k {
            return Err(bad(&json_path, format!("{what}: index {} (floors are numbered 0, 1, ... in order)", f.index)));
        }
        if !(f.y.is_finite() && f.origin.iter().all(|v| v.is_finite())) || f.width == 0 || f.height == 0 || f.width > 20_000 || f.height > 20_000 {
            return Err(bad(&json_path, format!("{what}: y and origin must be finite and width, height in 1..=20000")));
        }
        if k > 0 && f.y <= r.floors[k - 1].y {
            return Err(bad(&json_path, format!("{what}: y {} is not above floor {}'s {}", f.y, k - 1, r.floors[k - 1].y)));
        }
        let path = dir.join(&f.navmap);
        let cells = read_npy(&path, Dtype::U8, &[f.height, f.width])?;
        if let Some(i) = cells.iter().position(|&c| c > 1) {
            return Err(bad(&path, format!("cell (row {}, col {}) is {}: cells must be 0 or 1", i / f.width, i % f.width, cells[i])));
        }
        if !cells.contains(&1) {
            return Err(bad(&path, "no navigable cell"));
        }
        let mut map = NavMap::new_blocked(f.index, f.y, f.origin, res, f.width, f.height, r.profile.agent_radius);
        map.cells = cells;
        navmaps.push(map);
    }
    let l = &r.lattice;
    if !(l.spacing.is_finite() && l.spacing > 0.0 && l.spacing <= 0.5 + 1e-12 && l.grid_origin.iter().all(|v| v.is_finite())) {
        return Err(bad(&json_path, "lattice: spacing must be in (0, 0.5] m and grid_origin finite"));
    }
    if l.face_size == 0 || l.face_size > MAX_FACE_SIZE {
        return Err(bad(&json_path, format!("lattice: face_size {} is outside 1..={MAX_FACE_SIZE}", l.face_size)));
    }
    if l.nodes.is_empty() {
        return Err(bad(&json_path, "lattice: no nodes"));
    }
    for (k, n) in l.nodes.iter().enumerate() {
        if !n.position.iter().all(|v| v.is_finite()) || n.floor as usize >= navmaps.len() {
            return Err(bad(&json_path, format!("lattice node {k}: position must be finite and floor one of the {} floors", navmaps.len())));
        }
        if !navmaps[n.floor as usize].is_navigable(n.position) {
            return Err(bad(&json_path, format!("lattice node {k} at {:?} is not navigable in floor {}'s map", n.position, n.floor)));
        }
    }
    let graph_from_maps = r.graph.is_none();
    let graph = match r.graph {
        Some(g) => {
            let n = g.viewpoints.len();
            if let Some(&[a, b]) = g.edges.iter().find(|&&[a, b]| a >= b || b >= n) {
                return Err(bad(&json_path, format!("graph: edge [{a}, {b}] (edges join existing viewpoints, lower index first; {n} viewpoints)")));
            }
            if let Some(v) = g.viewpoints.iter().find(|v| !v.position.iter().all(|x| x.is_finite()) || v.floor as usize >= navmaps.len()) {
                return Err(bad(&json_path, format!("graph: viewpoint {}: position must be finite and floor one of the {} floors", v.id, navmaps.len())));
            }
            g
        }
        None => graph_of_floors(&navmaps),
    };
    let s = l.face_size as usize;
    let obs = dir.join(&r.observations);
    let mut node_files = Vec::with_capacity(l.nodes.len());
    for k in 0..l.nodes.len() {
        let (rgb, depth) = (obs.join(format!("{k}.rgb.npy")), obs.join(format!("{k}.depth.npy")));
        check_npy_header(&rgb, Dtype::U8, &[6, s, s, 3])?;
        check_npy_header(&depth, Dtype::F32, &[6, s, s])?;
        node_files.push((rgb, depth));
    }
    let mut generator = r.generator;
    if let serde_json::Value::Object(m) = &mut generator {
        m.insert("recording_folder".into(), serde_json::json!({ "format": RECORDING_FORMAT, "version": RECORDING_VERSION, "graph_from_maps": graph_from_maps }));
    }
    let meta = SceneMeta {
        format_version: FORMAT_VERSION,
        scene_id: r.scene_id,
        source: r.source,
        generator,
        floors: r.floors.iter().map(|f| Floor { index: f.index, y: f.y }).collect(),
        bounds_min: r.bounds_min,
        bounds_max: r.bounds_max,
        navmap_agent_radius: r.profile.agent_radius,
        profile: r.profile,
        navmap_resolution: res,
    };
    Ok(Checked { header: SceneHeader { meta, navmaps, graph, lattice: r.lattice }, node_files, graph_from_maps })
}

/// One node's cube from its two files; depth in metres goes through the one metres-to-mm rule.
fn read_cube(rgb: &Path, depth: &Path, size: u32) -> Result<CubeFaces, RecordError> {
    let s = size as usize;
    let rgb_bytes = read_npy(rgb, Dtype::U8, &[6, s, s, 3])?;
    let depth_bytes = read_npy(depth, Dtype::F32, &[6, s, s])?;
    let face = s * s;
    Ok(CubeFaces::render(size, |f| {
        let i = f.index();
        let rgb = rgb_bytes[i * face * 3..(i + 1) * face * 3].to_vec();
        let depth = depth_bytes[i * face * 4..(i + 1) * face * 4]
            .chunks_exact(4)
            .map(|b| {
                let d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                // Habitat's depth sensor writes 0 where nothing was hit.
                if d.is_finite() && d > 0.0 { cubemap::depth_mm(d) } else { 0 }
            })
            .collect();
        (rgb, depth)
    }))
}

/// Pack the recording folder `dir` into the capture `out`. A node file that breaks while
/// writing removes the partial capture.
pub fn pack(dir: &Path, out: &Path) -> Result<FolderReport, RecordError> {
    let c = check(dir)?;
    let write = || -> Result<(), RecordError> {
        let mut w = CaptureWriter::create(out, &c.header)?;
        for (k, (rgb, depth)) in c.node_files.iter().enumerate() {
            w.write_node(k, &read_cube(rgb, depth, c.header.lattice.face_size)?)?;
        }
        w.finish()?;
        Ok(())
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(out);
        return Err(e);
    }
    Ok(FolderReport {
        scene_id: c.header.meta.scene_id.clone(),
        floors: c.header.navmaps.len(),
        lattice_nodes: c.header.lattice.nodes.len(),
        viewpoints: c.header.graph.viewpoints.len(),
        graph_from_maps: c.graph_from_maps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        npy_in(descr, "False", shape, data)
    }

    fn npy_in(descr: &str, fortran_order: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        let mut h = format!("{{'descr': '{descr}', 'fortran_order': {fortran_order}, 'shape': {shape}, }}");
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend((h.len() as u16).to_le_bytes());
        out.extend(h.as_bytes());
        out.extend(data);
        out
    }

    #[test]
    fn npy_headers_parse_and_wrong_ones_are_named() {
        let p = Path::new("x.npy");
        let ok = |b: Vec<u8>, d, shape: &[usize]| npy_header(p, &b[..], d, shape);
        ok(npy("|u1", "(2, 3)", &[0; 6]), Dtype::U8, &[2, 3]).unwrap();
        ok(npy("<f4", "(6, 4, 4)", &[]), Dtype::F32, &[6, 4, 4]).unwrap();
        ok(npy("<f4", "(5,)", &[]), Dtype::F32, &[5]).unwrap();
        let e = ok(npy("<f8", "(2,)", &[]), Dtype::F32, &[2]).unwrap_err().to_string();
        assert!(e.contains("x.npy") && e.contains("<f8"), "{e}");
        let e = ok(npy("<f4", "(2, 3)", &[]), Dtype::F32, &[3, 2]).unwrap_err().to_string();
        assert!(e.contains("[2, 3]") && e.contains("[3, 2]"), "{e}");
        let e = npy_header(p, &b"PNG....data"[..], Dtype::U8, &[1]).unwrap_err().to_string();
        assert!(e.contains("x.npy") && e.contains("not a readable .npy"), "{e}");
        let e = ok(npy_in("|u1", "True", "(2, 3)", &[0; 6]), Dtype::U8, &[2, 3]).unwrap_err().to_string();
        assert!(e.contains("C order"), "{e}");
    }

    #[test]
    fn npy_data_length_is_checked_against_the_shape() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("m.npy");
        std::fs::write(&f, npy("|u1", "(2, 3)", &[7; 6])).unwrap();
        assert_eq!(read_npy(&f, Dtype::U8, &[2, 3]).unwrap(), vec![7; 6]);
        check_npy_header(&f, Dtype::U8, &[2, 3]).unwrap();
        std::fs::write(&f, npy("|u1", "(2, 3)", &[7; 5])).unwrap();
        assert!(read_npy(&f, Dtype::U8, &[2, 3]).unwrap_err().to_string().contains("5 data bytes"));
        assert!(check_npy_header(&f, Dtype::U8, &[2, 3]).unwrap_err().to_string().contains("its header says"));
    }
}

//! A synthetic scene as a GLB: the renderer's surfaces (`RenderScene::patches`) as triangles
//! with their rendered colour in `COLOR_0`, so `vln record` on this file can be checked against
//! the scene's capture, whose pixels are known exactly.
//!
//! Layout of the file: one mesh, one primitive, four vertices per patch (no sharing, so every
//! rectangle keeps its own flat colour), `POSITION` (f32), `NORMAL` (f32), `COLOR_0` (RGBA u8,
//! normalized: the renderer's output bytes, lighting baked in, alpha 255) and u32 indices,
//! wound counter-clockwise seen from the side the patch faces. Units are metres, y up:
//! Habitat's frame, which is glTF's.

use super::render::{face_axes, Patch, RenderScene};
use gltf::json;
use json::validation::Checked::Valid;
use json::validation::USize64;
use std::borrow::Cow;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum MeshWriteError {
    #[error("writing {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("encoding the glTF of {path}")]
    Encode {
        path: PathBuf,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// Vertex positions, normals, colours and triangle indices of the patches.
pub struct Triangles {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub colours: Vec<[u8; 4]>,
    pub indices: Vec<u32>,
}

/// The patches' triangles; each patch cut into `split` x `split` quads (1: two triangles a
/// patch), which changes no pixel and makes meshes of any size for timing the recorder.
pub fn triangles(patches: &[Patch], split: u32) -> Triangles {
    let mut t = Triangles { positions: Vec::new(), normals: Vec::new(), colours: Vec::new(), indices: Vec::new() };
    let n = split.max(1);
    let sub = patches.iter().flat_map(|p| {
        (0..n * n).map(move |k| {
            let (i, j) = ((k % n) as f32, (k / n) as f32);
            let at = |lo: f32, hi: f32, f: f32| lo + (hi - lo) * f / n as f32;
            let lo = [at(p.lo[0], p.hi[0], i), at(p.lo[1], p.hi[1], j)];
            let hi = [if i as u32 + 1 == n { p.hi[0] } else { at(p.lo[0], p.hi[0], i + 1.0) }, if j as u32 + 1 == n { p.hi[1] } else { at(p.lo[1], p.hi[1], j + 1.0) }];
            Patch { lo, hi, ..*p }
        })
    });
    for p in sub {
        let p = &p;
        let (u, v) = face_axes(p.axis);
        let corner = |a: f32, b: f32| {
            let mut q = [0.0f32; 3];
            q[p.axis] = p.plane;
            q[u] = a;
            q[v] = b;
            q
        };
        let base = t.positions.len() as u32;
        t.positions.extend([corner(p.lo[0], p.lo[1]), corner(p.hi[0], p.lo[1]), corner(p.hi[0], p.hi[1]), corner(p.lo[0], p.hi[1])]);
        let mut n = [0.0f32; 3];
        n[p.axis] = if p.positive { 1.0 } else { -1.0 };
        t.normals.extend([n; 4]);
        t.colours.extend([[p.rgb[0], p.rgb[1], p.rgb[2], 255]; 4]);
        // e_u x e_v is +x, -y, +z for normals along x, y, z: flip the winding where that is
        // not the side the patch faces.
        let uv_sign = if p.axis == 1 { -1.0 } else { 1.0 };
        if (n[p.axis] > 0.0) == (uv_sign > 0.0) {
            t.indices.extend([base, base + 1, base + 2, base, base + 2, base + 3]);
        } else {
            t.indices.extend([base, base + 2, base + 1, base, base + 3, base + 2]);
        }
    }
    t
}

/// Write the scene's GLB.
pub fn write_glb(scene: &RenderScene, path: &Path, split: u32) -> Result<usize, MeshWriteError> {
    let t = triangles(&scene.patches(), split);
    let bytes = glb_bytes(&t).map_err(|source| MeshWriteError::Encode { path: path.into(), source })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| MeshWriteError::Io { path: dir.into(), source })?;
    }
    std::fs::write(path, bytes).map_err(|source| MeshWriteError::Io { path: path.into(), source })?;
    Ok(t.indices.len() / 3)
}

fn accessor(view: json::Index<json::buffer::View>, count: usize, component: json::accessor::ComponentType, type_: json::accessor::Type, normalized: bool) -> json::Accessor {
    json::Accessor {
        buffer_view: Some(view),
        byte_offset: Some(USize64(0)),
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(component)),
        extensions: Default::default(),
        extras: Default::default(),
        type_: Valid(type_),
        min: None,
        max: None,
        name: None,
        normalized,
        sparse: None,
    }
}

pub fn glb_bytes(t: &Triangles) -> Result<Vec<u8>, Box<dyn std::error::Error + Send + Sync>> {
    let mut bin: Vec<u8> = Vec::new();
    let mut root = json::Root::default();
    let mut views = Vec::new();
    let sections: [(Vec<u8>, Option<json::buffer::Target>); 4] = [
        (t.positions.iter().flatten().flat_map(|f| f.to_le_bytes()).collect(), Some(json::buffer::Target::ArrayBuffer)),
        (t.normals.iter().flatten().flat_map(|f| f.to_le_bytes()).collect(), Some(json::buffer::Target::ArrayBuffer)),
        (t.colours.iter().flatten().copied().collect(), Some(json::buffer::Target::ArrayBuffer)),
        (t.indices.iter().flat_map(|i| i.to_le_bytes()).collect(), Some(json::buffer::Target::ElementArrayBuffer)),
    ];
    let buffer = json::Index::new(0);
    for (data, target) in sections {
        let offset = bin.len();
        bin.extend_from_slice(&data);
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        views.push(root.push(json::buffer::View {
            buffer,
            byte_length: USize64::from(data.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: Default::default(),
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        }));
    }
    root.push(json::Buffer { byte_length: USize64::from(bin.len()), extensions: Default::default(), extras: Default::default(), name: None, uri: None });
    use json::accessor::{ComponentType as C, Type as T};
    let mut positions = accessor(views[0], t.positions.len(), C::F32, T::Vec3, false);
    // glTF requires POSITION's bounds.
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &t.positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if !t.positions.is_empty() {
        positions.min = Some(json::Value::from(lo.to_vec()));
        positions.max = Some(json::Value::from(hi.to_vec()));
    }
    let positions = root.push(positions);
    let normals = root.push(accessor(views[1], t.normals.len(), C::F32, T::Vec3, false));
    let colours = root.push(accessor(views[2], t.colours.len(), C::U8, T::Vec4, true));
    let indices = root.push(accessor(views[3], t.indices.len(), C::U32, T::Scalar, false));
    let material = root.push(json::Material { double_sided: true, name: Some("vertex colours".into()), ..Default::default() });
    let primitive = json::mesh::Primitive {
        attributes: [(Valid(json::mesh::Semantic::Positions), positions), (Valid(json::mesh::Semantic::Normals), normals), (Valid(json::mesh::Semantic::Colors(0)), colours)].into_iter().collect(),
        extensions: Default::default(),
        extras: Default::default(),
        indices: Some(indices),
        material: Some(material),
        mode: Valid(json::mesh::Mode::Triangles),
        targets: None,
    };
    let mesh = root.push(json::Mesh { extensions: Default::default(), extras: Default::default(), name: Some("scene".into()), primitives: vec![primitive], weights: None });
    let node = root.push(json::Node { mesh: Some(mesh), ..Default::default() });
    let scene = root.push(json::Scene { extensions: Default::default(), extras: Default::default(), name: None, nodes: vec![node] });
    root.scene = Some(scene);
    root.asset.generator = Some(format!("vln {}", env!("CARGO_PKG_VERSION")));
    let json_bytes = root.to_vec()?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
        json: Cow::Owned(json_bytes),
        bin: Some(Cow::Owned(bin)),
    };
    Ok(glb.to_vec()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::generate::{generate_layout, GenerateOptions};

    #[test]
    fn glb_reads_back_with_every_patch_and_its_colour() {
        let layout = generate_layout("m", 3, &GenerateOptions::default());
        let scene = RenderScene::new(&layout);
        let patches = scene.patches();
        let t = triangles(&patches, 1);
        let bytes = glb_bytes(&t).unwrap();
        let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
        let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
        let r = prim.reader(|b| Some(&buffers[b.index()]));
        let pos: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
        let col: Vec<[u8; 4]> = r.read_colors(0).unwrap().into_rgba_u8().collect();
        let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
        assert_eq!(pos, t.positions);
        assert_eq!(col, t.colours);
        assert_eq!(idx.len(), patches.len() * 6);
        // Every triangle's winding normal points the way its patch faces.
        for (k, tri) in idx.chunks(3).enumerate() {
            let [a, b, c] = [pos[tri[0] as usize], pos[tri[1] as usize], pos[tri[2] as usize]];
            let (e1, e2) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
            let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
            let p = &patches[k / 2];
            let s = n[p.axis] * if p.positive { 1.0 } else { -1.0 };
            assert!(s > 0.0 || (p.hi[0] - p.lo[0]) * (p.hi[1] - p.lo[1]) < 1e-9, "patch {k} {p:?} normal {n:?}");
        }
    }
}

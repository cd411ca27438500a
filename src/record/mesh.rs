//! Scene meshes in: glTF/GLB through the `gltf` crate and PLY (Matterport3D's `.ply`)
//! through `ply-rs-bw`, flattened to one triangle soup in Habitat's world frame with what
//! each triangle's colour comes from.

use super::RecordError;
use nalgebra::{Matrix4, Vector4};
use std::path::Path;

/// Which axis of the file points up. glTF's is +y (Habitat's); Matterport3D's `.glb` are
/// z-up, which habitat-sim's MP3D scene config turns with `up = [0, 0, 1], front = [0, 1, 0]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    Y,
    Z,
}

/// An RGBA8 base colour texture.
pub struct Texture {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

/// Where the triangles' colours come from, counted for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ColourSources {
    pub textured: usize,
    pub vertex_colours: usize,
    pub material_colour: usize,
    /// Triangles of a PLY without vertex colours, drawn in [`DEFAULT_GREY`].
    pub default_grey: usize,
}

/// The colour of a PLY mesh without vertex colours: 128/255 grey, written as byte 128.
pub const DEFAULT_GREY: [f32; 4] = [128.0 / 255.0, 128.0 / 255.0, 128.0 / 255.0, 1.0];

pub struct SceneMesh {
    pub positions: Vec<[f32; 3]>,
    /// Per vertex: texture coordinates (0 where the primitive has none).
    pub uvs: Vec<[f32; 2]>,
    /// Per vertex: base colour factor times `COLOR_0` (the factor alone without it), 0..1.
    pub colours: Vec<[f32; 4]>,
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle: its base colour texture, when it has one and texture coordinates.
    pub triangle_texture: Vec<Option<u32>>,
    pub textures: Vec<Texture>,
    pub sources: ColourSources,
}

impl SceneMesh {
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for p in &self.positions {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }
}

fn rgba8(img: &gltf::image::Data) -> Option<Vec<u8>> {
    use gltf::image::Format as F;
    let px = &img.pixels;
    Some(match img.format {
        F::R8G8B8A8 => px.clone(),
        F::R8G8B8 => px.chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect(),
        F::R8G8 => px.chunks_exact(2).flat_map(|c| [c[0], c[0], c[0], c[1]]).collect(),
        F::R8 => px.iter().flat_map(|&c| [c, c, c, 255]).collect(),
        // 16-bit textures: the high byte (little-endian samples).
        F::R16G16B16A16 => px.chunks_exact(8).flat_map(|c| [c[1], c[3], c[5], c[7]]).collect(),
        F::R16G16B16 => px.chunks_exact(6).flat_map(|c| [c[1], c[3], c[5], 255]).collect(),
        _ => return None,
    })
}

/// File frame to Habitat's: identity for y up, (x, y, z) -> (x, z, -y) for z up.
fn up_frame(up: UpAxis) -> Matrix4<f64> {
    match up {
        UpAxis::Y => Matrix4::identity(),
        UpAxis::Z => Matrix4::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    }
}

/// Read a glTF or GLB file (external buffers and images relative to it).
pub fn load_gltf(path: &Path, up: UpAxis) -> Result<SceneMesh, RecordError> {
    let bad = |reason: String| RecordError::Mesh { path: path.into(), reason };
    let (doc, buffers, images) = gltf::import(path).map_err(|source| RecordError::Gltf { path: path.into(), source })?;
    let textures: Vec<Texture> = images
        .iter()
        .enumerate()
        .map(|(i, img)| rgba8(img).map(|rgba| Texture { width: img.width, height: img.height, rgba }).ok_or_else(|| bad(format!("image {i}: pixel format {:?} is not supported", img.format))))
        .collect::<Result<_, _>>()?;
    let mut mesh = SceneMesh { positions: vec![], uvs: vec![], colours: vec![], triangles: vec![], triangle_texture: vec![], textures, sources: ColourSources::default() };
    // File frame to Habitat's: identity for y up, (x, y, z) -> (x, z, -y) for z up.
    let frame = up_frame(up);
    let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => doc.nodes().collect(),
    };
    let mut stack: Vec<(gltf::Node, Matrix4<f64>)> = roots.into_iter().map(|n| (n, frame)).collect();
    while let Some((node, parent)) = stack.pop() {
        let m = parent * Matrix4::from_fn(|r, c| node.transform().matrix()[c][r] as f64);
        for child in node.children() {
            stack.push((child, m));
        }
        let Some(gmesh) = node.mesh() else { continue };
        for prim in gmesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let Some(pos) = reader.read_positions() else { continue };
            let base = mesh.positions.len() as u32;
            for p in pos {
                let w = m * Vector4::new(p[0] as f64, p[1] as f64, p[2] as f64, 1.0);
                mesh.positions.push([w.x as f32, w.y as f32, w.z as f32]);
            }
            let n = mesh.positions.len() - base as usize;
            let pbr = prim.material().pbr_metallic_roughness();
            let factor = pbr.base_color_factor();
            let tex = pbr.base_color_texture();
            let uvs: Option<Vec<[f32; 2]>> = tex.as_ref().and_then(|t| reader.read_tex_coords(t.tex_coord())).map(|c| c.into_f32().collect());
            let colours: Option<Vec<[f32; 4]>> = reader.read_colors(0).map(|c| c.into_rgba_f32().collect());
            let texture = match (&tex, &uvs) {
                (Some(t), Some(uv)) if uv.len() == n => Some(t.texture().source().index() as u32),
                _ => None,
            };
            mesh.uvs.extend(uvs.filter(|uv| uv.len() == n).unwrap_or_else(|| vec![[0.0; 2]; n]));
            match colours.filter(|c| c.len() == n) {
                Some(c) => mesh.colours.extend(c.iter().map(|c| [c[0] * factor[0], c[1] * factor[1], c[2] * factor[2], c[3] * factor[3]])),
                None => mesh.colours.extend(std::iter::repeat_n(factor, n)),
            }
            let has_colours = reader.read_colors(0).is_some();
            let idx: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            for t in idx.chunks_exact(3) {
                if t.iter().any(|&i| i as usize >= n) {
                    return Err(bad(format!("mesh {} has an index past its {n} vertices", gmesh.index())));
                }
                mesh.triangles.push([base + t[0], base + t[1], base + t[2]]);
                mesh.triangle_texture.push(texture);
                match (texture, has_colours) {
                    (Some(_), _) => mesh.sources.textured += 1,
                    (None, true) => mesh.sources.vertex_colours += 1,
                    (None, false) => mesh.sources.material_colour += 1,
                }
            }
        }
    }
    if mesh.triangles.is_empty() {
        return Err(bad("no triangles".into()));
    }
    Ok(mesh)
}

/// Read a scene mesh by its extension (.glb, .gltf, .ply).
pub fn load(path: &Path, up: UpAxis) -> Result<SceneMesh, RecordError> {
    match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
        Some("glb" | "gltf") => load_gltf(path, up),
        Some("ply") => super::ply::load_ply(path, up),
        other => Err(RecordError::Mesh { path: path.into(), reason: format!("unsupported mesh type {:?} (glb, gltf and ply are read)", other.unwrap_or("")) }),
    }
}

/// A point of the file in Habitat's frame.
pub(super) fn to_world(up: UpAxis, p: [f32; 3]) -> [f32; 3] {
    match up {
        UpAxis::Y => p,
        UpAxis::Z => [p[0], p[2], -p[1]],
    }
}

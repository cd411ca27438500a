//! PLY scene meshes (Matterport3D ships its houses as `.ply`) through the `ply-rs-bw` crate:
//! ASCII and binary (either byte order); the `vertex` element's `x`, `y`, `z` (any numeric
//! type) and optional `red`, `green`, `blue` colours (`uchar`, or floats in 0..1; `diffuse_`
//! names too); the `face` element's `vertex_indices` (or `vertex_index`) list, each polygon
//! cut into a fan from its first vertex. Other elements and properties (normals, texture
//! coordinates, Matterport3D's `material_id`, `segment_id`, `category_id`) are read past.

use super::mesh::{to_world, ColourSources, SceneMesh, UpAxis, DEFAULT_GREY};
use super::RecordError;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{Property, PropertyAccess, PropertyAccessResult};
use std::path::Path;

#[derive(Default)]
struct Vertex {
    p: [f32; 3],
    rgb: [Option<u8>; 3],
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Self::default()
    }
    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let (slot, colour) = match name {
            "x" => (0, false),
            "y" => (1, false),
            "z" => (2, false),
            "red" | "diffuse_red" => (0, true),
            "green" | "diffuse_green" => (1, true),
            "blue" | "diffuse_blue" => (2, true),
            _ => return PropertyAccessResult::Ignored,
        };
        if colour {
            match property.to_u8_color_lossy() {
                Some(c) => self.rgb[slot] = Some(c),
                None => return PropertyAccessResult::UnsupportedType,
            }
        } else {
            match property.to_f32_lossy() {
                Some(v) => self.p[slot] = v,
                None => return PropertyAccessResult::UnsupportedType,
            }
        }
        PropertyAccessResult::Set
    }
}

#[derive(Default)]
struct Face {
    indices: Option<Vec<u32>>,
}

impl PropertyAccess for Face {
    fn new() -> Self {
        Self::default()
    }
    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        if name != "vertex_indices" && name != "vertex_index" {
            return PropertyAccessResult::Ignored;
        }
        match property.to_u32_list() {
            Some(l) => {
                self.indices = Some(l);
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::UnsupportedType,
        }
    }
}

/// An element this reader does not use, read past.
struct Skip;

impl PropertyAccess for Skip {
    fn new() -> Self {
        Skip
    }
}

/// Read a PLY mesh. Vertex colours when every vertex has all three; else [`DEFAULT_GREY`].
pub fn load_ply(path: &Path, up: UpAxis) -> Result<SceneMesh, RecordError> {
    let bad = |reason: String| RecordError::Mesh { path: path.into(), reason };
    let parse = |source| RecordError::Ply { path: path.into(), source };
    let file = std::fs::File::open(path).map_err(|source| RecordError::Io { path: path.into(), source })?;
    let mut reader = Reader::new(std::io::BufReader::with_capacity(1 << 20, file));
    let header = Parser::<Skip>::new().read_header(&mut reader).map_err(parse)?;
    let (mut vertices, mut faces): (Option<Vec<Vertex>>, Option<Vec<Face>>) = (None, None);
    for (name, def) in &header.elements {
        match name.as_str() {
            "vertex" => {
                if let Some(missing) = ["x", "y", "z"].into_iter().find(|k| !def.properties.contains_key(*k)) {
                    return Err(bad(format!("element vertex has no property {missing}")));
                }
                vertices = Some(Parser::<Vertex>::new().read_payload_for_element(&mut reader, def, &header).map_err(parse)?);
            }
            "face" => {
                if !def.properties.contains_key("vertex_indices") && !def.properties.contains_key("vertex_index") {
                    return Err(bad("element face has no list property vertex_indices (or vertex_index)".into()));
                }
                faces = Some(Parser::<Face>::new().read_payload_for_element(&mut reader, def, &header).map_err(parse)?);
            }
            _ => {
                Parser::<Skip>::new().read_payload_for_element(&mut reader, def, &header).map_err(parse)?;
            }
        }
    }
    let vertices = vertices.ok_or_else(|| bad("no vertex element".into()))?;
    let faces = faces.ok_or_else(|| bad("no face element (a point cloud is not a scene mesh)".into()))?;
    let coloured = !vertices.is_empty() && vertices.iter().all(|v| v.rgb.iter().all(Option::is_some));
    let n = vertices.len();
    let mut mesh = SceneMesh {
        positions: vertices.iter().map(|v| to_world(up, v.p)).collect(),
        uvs: vec![[0.0; 2]; n],
        colours: if coloured { vertices.iter().map(|v| [v.rgb[0], v.rgb[1], v.rgb[2]].map(|c| c.unwrap_or(0) as f32 / 255.0)).map(|c| [c[0], c[1], c[2], 1.0]).collect() } else { vec![DEFAULT_GREY; n] },
        triangles: vec![],
        triangle_texture: vec![],
        textures: vec![],
        sources: ColourSources::default(),
    };
    for (f, face) in faces.iter().enumerate() {
        let idx = face.indices.as_deref().unwrap_or(&[]);
        if let Some(&i) = idx.iter().find(|&&i| i as usize >= n) {
            return Err(bad(format!("face {f} has vertex index {i}, past the {n} vertices")));
        }
        // A polygon as a fan from its first vertex; faces of fewer than three are skipped.
        for k in 1..idx.len().saturating_sub(1) {
            mesh.triangles.push([idx[0], idx[k], idx[k + 1]]);
        }
    }
    if mesh.triangles.is_empty() {
        return Err(bad("no triangles".into()));
    }
    mesh.triangle_texture = vec![None; mesh.triangles.len()];
    if coloured {
        mesh.sources.vertex_colours = mesh.triangles.len();
    } else {
        mesh.sources.default_grey = mesh.triangles.len();
    }
    Ok(mesh)
}

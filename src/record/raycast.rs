//! Ray casting a scene mesh with parry3d's BVH (`TriMesh`), and the cube faces a lattice node
//! stores, in exactly the synthetic renderer's camera conventions.
//!
//! Rays carry the camera-frame direction scaled to z = -1, so the hit parameter is the face
//! camera's z-depth. Colours are unlit: a texture's texel (nearest, times the base colour factor
//! and vertex colour), else the interpolated vertex colour, else the material colour, as bytes
//! unchanged; habitat-sim draws a scene mesh without lights by default, so a mesh's baked
//! appearance is what the agent sees.

use super::mesh::SceneMesh;
use super::RecordError;
use crate::format::cubemap::{depth_mm, pixel_ray, CubeFace, CubeFaces};
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use rayon::prelude::*;
use std::path::Path;

/// Farthest hit looked for, metres along a unit ray (depth stores at most 65.535 m).
const MAX_RANGE: f32 = 1000.0;

pub struct Caster<'a> {
    pub mesh: &'a SceneMesh,
    bvh: TriMesh,
    /// Unit normal of each triangle by its winding (zero for a degenerate one).
    normals: Vec<[f32; 3]>,
}

#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub t: f32,
    pub triangle: u32,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl<'a> Caster<'a> {
    pub fn new(mesh: &'a SceneMesh, path: &Path) -> Result<Self, RecordError> {
        let vertices: Vec<Vector> = mesh.positions.iter().map(|p| Vector::new(p[0], p[1], p[2])).collect();
        // No flags: parry keeps the triangles in input order, so a hit's sub-shape id is the
        // index into our per-triangle colours.
        let bvh = TriMesh::new(vertices, mesh.triangles.clone()).map_err(|e| RecordError::Mesh { path: path.into(), reason: format!("building the BVH: {e:?}") })?;
        let normals = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
                let n = cross(sub(b, a), sub(c, a));
                let l = dot(n, n).sqrt();
                if l > 0.0 { n.map(|x| x / l) } else { [0.0; 3] }
            })
            .collect();
        Ok(Self { mesh, bvh, normals })
    }

    pub fn triangle_count(&self) -> usize {
        self.mesh.triangles.len()
    }

    /// Winding normal of a triangle.
    pub fn normal(&self, triangle: u32) -> [f32; 3] {
        self.normals[triangle as usize]
    }

    /// Nearest hit along o + t d, t > 0, either side of a triangle.
    pub fn cast(&self, o: [f32; 3], d: [f32; 3]) -> Option<Hit> {
        let len = dot(d, d).sqrt();
        let ray = Ray::new(Vector::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2]));
        let hit = self.bvh.cast_local_ray_and_get_normal(&ray, MAX_RANGE / len, false)?;
        (hit.time_of_impact > 0.0).then_some(Hit { t: hit.time_of_impact, triangle: hit.subshape })
    }

    /// Colour of a hit point: texture (nearest texel, wrapping), vertex colour or material.
    pub fn colour(&self, p: [f32; 3], triangle: u32) -> [u8; 3] {
        let m = self.mesh;
        let [ia, ib, ic] = m.triangles[triangle as usize].map(|i| i as usize);
        let (a, b, c) = (m.positions[ia], m.positions[ib], m.positions[ic]);
        // Barycentric weights of p.
        let (v0, v1, v2) = (sub(b, a), sub(c, a), sub(p, a));
        let (d00, d01, d11, d20, d21) = (dot(v0, v0), dot(v0, v1), dot(v1, v1), dot(v2, v0), dot(v2, v1));
        let den = d00 * d11 - d01 * d01;
        let (wb, wc) = if den.abs() > 0.0 { ((d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den) } else { (0.0, 0.0) };
        let w = [1.0 - wb - wc, wb, wc];
        let lerp4 = |q: [[f32; 4]; 3]| std::array::from_fn::<f32, 4, _>(|k| w[0] * q[0][k] + w[1] * q[1][k] + w[2] * q[2][k]);
        let mut rgb = lerp4([m.colours[ia], m.colours[ib], m.colours[ic]]);
        if let Some(t) = m.triangle_texture[triangle as usize].and_then(|t| m.textures.get(t as usize)) {
            let uv = [0, 1].map(|k| w[0] * m.uvs[ia][k] + w[1] * m.uvs[ib][k] + w[2] * m.uvs[ic][k]);
            let x = ((uv[0] - uv[0].floor()) * t.width as f32) as u32;
            let y = ((uv[1] - uv[1].floor()) * t.height as f32) as u32;
            let i = 4 * (y.min(t.height - 1) as usize * t.width as usize + x.min(t.width - 1) as usize);
            for k in 0..3 {
                rgb[k] *= t.rgba[i + k] as f32 / 255.0;
            }
        }
        [0, 1, 2].map(|k| (rgb[k] * 255.0 + 0.5).clamp(0.0, 255.0) as u8)
    }

    /// One cube face: RGB and z-depth in millimetres (0 where nothing is hit), rows in
    /// parallel; each pixel is a pure function of its ray, so any thread count gives the
    /// same bytes.
    pub fn render_face(&self, eye: [f64; 3], face: CubeFace, size: u32) -> (Vec<u8>, Vec<u16>) {
        let n = size as usize * size as usize;
        let (mut rgb, mut depth) = (vec![0u8; n * 3], vec![0u16; n]);
        let rot = face.camera_to_world();
        let e = eye.map(|c| c as f32);
        rgb.par_chunks_mut((size as usize * 3).max(1)).zip(depth.par_chunks_mut((size as usize).max(1))).enumerate().for_each(|(v, (rrow, drow))| {
            for u in 0..size {
                let r = rot * pixel_ray(u, v as u32, size, size, std::f64::consts::FRAC_PI_2);
                let d = [r.x as f32, r.y as f32, r.z as f32];
                if let Some(h) = self.cast(e, d) {
                    let p = [e[0] + d[0] * h.t, e[1] + d[1] * h.t, e[2] + d[2] * h.t];
                    let i = u as usize;
                    rrow[i * 3..i * 3 + 3].copy_from_slice(&self.colour(p, h.triangle));
                    drow[i] = depth_mm(h.t);
                }
            }
        });
        (rgb, depth)
    }

    pub fn render_cube(&self, eye: [f64; 3], size: u32) -> CubeFaces {
        CubeFaces::render(size, |face| self.render_face(eye, face, size))
    }
}

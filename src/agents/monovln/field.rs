//! monoVLN's feature field (seed 004, Sec. 3.3): every observation's per-pixel features,
//! back-projected with the downsampled depth, the intrinsics and the pose, grow a point cloud;
//! each point is an isotropic Gaussian of scale 2.5 cm, opacity 1 and no rotation (Sec. 4.1,
//! "Implementation Details"), so rendering is training-free splatting of points.
//!
//! Two renderings: (a) pinhole feature maps at the 12 panorama headings (30 degrees apart,
//! clockwise from straight ahead, as `perception::Panorama`), with a mask of the pixels no
//! Gaussian reached; (b) an agent-centred BEV map, 192 x 192 cells of 5 cm seen from above,
//! without the Gaussians more than 1 m above the agent (Sec. 3.4: they would be ceilings).
//!
//! Splatting follows 3DGS's rasteriser: Gaussians sorted front to back, alpha = opacity x the
//! 2-D Gaussian at the pixel centre (clamped at 0.99, skipped below 1/255), composited while the
//! transmittance lasts, over a black (zero) background, with 3DGS's 0.3 px^2 low-pass added to
//! the projected variance. Views are rendered in parallel (rayon), each alone, so the result is
//! the same at any thread count.

use crate::geometry::{heading_direction, Point3, Pose};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// Sec. 4.1: "Scale of Gaussians is 2.5cm, with opacity 1 and no rotation".
pub const GAUSSIAN_SCALE: f64 = 0.025;
pub const OPACITY: f64 = 1.0;
/// Sec. 3.4: an agent-centric BEV of 192 x 192 pixels, each a 5 cm x 5 cm region.
pub const BEV_SIZE: usize = 192;
pub const BEV_CELL: f64 = 0.05;
/// Sec. 3.4: Gaussians more than 1 m above the agent are left out of the BEV.
pub const BEV_MAX_ABOVE: f64 = 1.0;
/// 3DGS's rasteriser: the low-pass added to the projected covariance, alpha clamp and cut-off,
/// and the transmittance below which a pixel takes no more Gaussians.
const LOW_PASS_PX2: f64 = 0.3;
const ALPHA_MAX: f64 = 0.99;
const ALPHA_MIN: f64 = 1.0 / 255.0;
const T_MIN: f64 = 1e-4;
/// Points nearer the camera than this are not projected (3DGS's near plane).
const NEAR: f64 = 0.01;

/// A pinhole camera with square pixels: `width x height`, horizontal field of view in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub hfov: f64,
}

impl Intrinsics {
    pub fn focal(&self) -> f64 {
        (self.width as f64 / 2.0) / (self.hfov / 2.0).tan()
    }
}

/// Where the camera is: its centre in the world and its heading (Habitat: x right, y up,
/// looking along -z; heading is the yaw about +y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    pub centre: Point3,
    pub heading: f64,
}

impl CameraPose {
    /// The agent's camera `sensor_height` above its base.
    pub fn of_agent(pose: &Pose, sensor_height: f64) -> Self {
        CameraPose { centre: [pose.position[0], pose.position[1] + sensor_height, pose.position[2]], heading: pose.heading }
    }

    fn rotation(&self) -> Matrix3<f64> {
        crate::format::cubemap::yaw(self.heading)
    }
}

/// Per-pixel features of one view: (C, H, W), channel-major, the layout OVL-MAP's grid takes too.
pub use crate::maps::grid::FeatureImage;

/// A depth image in metres (z-depth along the optical axis), row-major, and the range in which
/// a reading is a surface (Habitat clips to [min, max]: a reading at max is "nothing in range").
#[derive(Debug, Clone, Copy)]
pub struct DepthImage<'a> {
    pub width: usize,
    pub height: usize,
    pub metres: &'a [f32],
    pub min: f64,
    pub max: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldError {
    #[error("feature image of {got} values, expected {channels} x {height} x {width}")]
    FeatureSize { got: usize, channels: usize, height: usize, width: usize },
    #[error("depth image of {got} values, expected {width} x {height}")]
    DepthSize { got: usize, width: usize, height: usize },
    #[error("the field holds {have}-channel features, the view gives {got}")]
    Channels { have: usize, got: usize },
}

/// What one observation added.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct AddOutcome {
    pub points: usize,
    /// Downsampled depth pixels without a surface in range (no point for them).
    pub invalid_pixels: usize,
}

/// A rendered feature map: features (C, H, W) and which pixels any Gaussian reached.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    pub features: Vec<f32>,
    /// Accumulated opacity per pixel (0: never observed).
    pub alpha: Vec<f32>,
    /// Alpha-weighted z-depth (perspective views) or height (BEV) per pixel, divided by the
    /// accumulated opacity; 0 where unobserved.
    pub depth: Vec<f32>,
}

impl Rendered {
    fn blank(channels: usize, height: usize, width: usize) -> Self {
        let n = height * width;
        Rendered { channels, height, width, features: vec![0.0; channels * n], alpha: vec![0.0; n], depth: vec![0.0; n] }
    }

    /// Pixels no Gaussian reached: the black areas of Sec. 3.5.
    pub fn unobserved(&self) -> Vec<bool> {
        self.alpha.iter().map(|&a| a <= 0.0).collect()
    }

    pub fn observed_fraction(&self) -> f64 {
        self.alpha.iter().filter(|&&a| a > 0.0).count() as f64 / self.alpha.len().max(1) as f64
    }
}

/// The growing point cloud of one episode.
#[derive(Debug, Clone, Default)]
pub struct FeatureField {
    channels: usize,
    positions: Vec<[f32; 3]>,
    features: Vec<f32>,
    /// Observations whose depth had no valid pixel (they added nothing).
    pub empty_observations: usize,
    pub observations: usize,
}

/// One Gaussian projected into a view, ready to composite.
#[derive(Debug, Clone, Copy)]
struct Splat {
    /// Sort key: camera distance (perspective) or depth below the overhead camera (BEV).
    key: f64,
    index: usize,
    u: f64,
    v: f64,
    var: f64,
}

impl FeatureField {
    pub fn new(channels: usize) -> Self {
        FeatureField { channels, ..Default::default() }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    pub fn channels(&self) -> usize {
        self.channels
    }

    pub fn position(&self, i: usize) -> Point3 {
        let p = self.positions[i];
        [p[0] as f64, p[1] as f64, p[2] as f64]
    }

    /// Bytes the points hold (positions and features).
    pub fn memory_bytes(&self) -> u64 {
        (self.positions.len() * std::mem::size_of::<[f32; 3]>() + self.features.len() * std::mem::size_of::<f32>()) as u64
    }

    /// One point with its feature (tests and the back-projection).
    pub fn push(&mut self, p: Point3, feature: &[f32]) -> Result<(), FieldError> {
        if feature.len() != self.channels {
            return Err(FieldError::Channels { have: self.channels, got: feature.len() });
        }
        self.positions.push([p[0] as f32, p[1] as f32, p[2] as f32]);
        self.features.extend_from_slice(feature);
        Ok(())
    }

    /// Back-project one view: the depth is sampled at the centre of each feature pixel (the
    /// "downsampled depth"), each valid sample becomes a point carrying that pixel's feature.
    /// A depth image with no valid pixel adds nothing and is counted, not an error.
    pub fn add_view(&mut self, camera: &CameraPose, hfov: f64, depth: &DepthImage, features: &FeatureImage) -> Result<AddOutcome, FieldError> {
        let (c, fh, fw) = (features.channels, features.height, features.width);
        if features.data.len() != c * fh * fw {
            return Err(FieldError::FeatureSize { got: features.data.len(), channels: c, height: fh, width: fw });
        }
        if depth.metres.len() != depth.width * depth.height {
            return Err(FieldError::DepthSize { got: depth.metres.len(), width: depth.width, height: depth.height });
        }
        if self.channels == 0 && self.positions.is_empty() {
            self.channels = c;
        }
        if c != self.channels {
            return Err(FieldError::Channels { have: self.channels, got: c });
        }
        self.observations += 1;
        let rot = camera.rotation();
        let centre = Vector3::from(camera.centre);
        let f = Intrinsics { width: fw, height: fh, hfov }.focal();
        let plane = fw * fh;
        let mut out = AddOutcome::default();
        let mut feat = vec![0f32; c];
        for v in 0..fh {
            for u in 0..fw {
                // the depth pixel under the feature pixel's centre (the same field of view)
                let du = (((u as f64 + 0.5) / fw as f64 * depth.width as f64) as usize).min(depth.width.saturating_sub(1));
                let dv = (((v as f64 + 0.5) / fh as f64 * depth.height as f64) as usize).min(depth.height.saturating_sub(1));
                let z = f64::from(depth.metres.get(dv * depth.width + du).copied().unwrap_or(0.0));
                if !(z.is_finite() && z > depth.min && z < depth.max) {
                    out.invalid_pixels += 1;
                    continue;
                }
                let x = (u as f64 + 0.5 - fw as f64 / 2.0) / f;
                let y = -(v as f64 + 0.5 - fh as f64 / 2.0) / f;
                let world = rot * (Vector3::new(x, y, -1.0) * z) + centre;
                for (k, fk) in feat.iter_mut().enumerate() {
                    *fk = features.data[k * plane + v * fw + u];
                }
                self.positions.push([world.x as f32, world.y as f32, world.z as f32]);
                self.features.extend_from_slice(&feat);
                out.points += 1;
            }
        }
        if out.points == 0 {
            self.empty_observations += 1;
        }
        Ok(out)
    }

    /// A pinhole feature map of the field from `camera`.
    pub fn render_view(&self, camera: &CameraPose, intr: &Intrinsics) -> Rendered {
        let rt = camera.rotation().transpose();
        let centre = Vector3::from(camera.centre);
        let f = intr.focal();
        let s_px = |z: f64| f * GAUSSIAN_SCALE / z;
        let mut splats: Vec<Splat> = Vec::new();
        for (i, p) in self.positions.iter().enumerate() {
            let cam = rt * (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - centre);
            let z = -cam.z;
            if z <= NEAR {
                continue;
            }
            let u = f * cam.x / z + intr.width as f64 / 2.0;
            let v = -f * cam.y / z + intr.height as f64 / 2.0;
            splats.push(Splat { key: z, index: i, u, v, var: s_px(z).powi(2) + LOW_PASS_PX2 });
        }
        let mut r = Rendered::blank(self.channels, intr.height, intr.width);
        self.composite(&mut splats, &mut r);
        r
    }

    /// The views at the 12 panorama headings, clockwise from `camera.heading` (view i looks at
    /// heading - i x 30 degrees), rendered in parallel.
    pub fn render_panorama(&self, camera: &CameraPose, intr: &Intrinsics) -> Vec<Rendered> {
        (0..crate::agents::perception::NUM_VIEWS)
            .into_par_iter()
            .map(|i| {
                let cam = CameraPose { centre: camera.centre, heading: crate::geometry::wrap_angle(camera.heading + crate::agents::etpnav::waypoints::cw_view_offset(i)) };
                self.render_view(&cam, intr)
            })
            .collect()
    }

    /// The agent-centred BEV: row 0 is farthest ahead, column 0 farthest left; the agent stands
    /// at the centre (between cells 95 and 96 on both axes). Gaussians more than
    /// [`BEV_MAX_ABOVE`] above the agent's base are left out; the overhead camera sees the
    /// highest first. `depth` holds the height above the agent of what each cell shows.
    pub fn render_bev(&self, agent: &Pose) -> Rendered {
        let fwd = heading_direction(agent.heading);
        let right = heading_direction(agent.heading - std::f64::consts::FRAC_PI_2);
        let half = BEV_SIZE as f64 / 2.0;
        let var = (GAUSSIAN_SCALE / BEV_CELL).powi(2) + LOW_PASS_PX2;
        let mut splats: Vec<Splat> = Vec::new();
        for (i, p) in self.positions.iter().enumerate() {
            let above = p[1] as f64 - agent.position[1];
            if above > BEV_MAX_ABOVE {
                continue;
            }
            let (dx, dz) = (p[0] as f64 - agent.position[0], p[2] as f64 - agent.position[2]);
            let ahead = dx * fwd[0] + dz * fwd[2];
            let side = dx * right[0] + dz * right[2];
            splats.push(Splat { key: -above, index: i, u: half + side / BEV_CELL, v: half - ahead / BEV_CELL, var });
        }
        let mut r = Rendered::blank(self.channels, BEV_SIZE, BEV_SIZE);
        self.composite(&mut splats, &mut r);
        // `composite` accumulated the sort key (minus the height): back to height above
        r.depth.iter_mut().for_each(|d| *d = -*d);
        r
    }

    /// Front-to-back alpha compositing of sorted splats into `r`. Features accumulate pixel by
    /// pixel (all channels of a pixel together, then one transpose to (C, H, W)): a splat
    /// touches few pixels but every channel.
    fn composite(&self, splats: &mut [Splat], r: &mut Rendered) {
        splats.sort_by(|a, b| a.key.total_cmp(&b.key).then(a.index.cmp(&b.index)));
        let (w, h, c) = (r.width as i64, r.height as i64, self.channels);
        let plane = r.width * r.height;
        let mut t = vec![1f64; plane];
        let mut depth = vec![0f64; plane];
        let mut acc = vec![0f32; plane * c];
        for s in splats.iter() {
            let radius = (3.0 * s.var.sqrt()).ceil() as i64;
            // pixel k covers [k, k + 1); its centre is k + 0.5
            let (cu, cv) = ((s.u - 0.5).floor() as i64, (s.v - 0.5).floor() as i64);
            let (u0, u1) = ((cu - radius).max(0), (cu + radius + 1).min(w - 1));
            let (v0, v1) = ((cv - radius).max(0), (cv + radius + 1).min(h - 1));
            if u0 > u1 || v0 > v1 {
                continue;
            }
            let feat = &self.features[s.index * c..(s.index + 1) * c];
            for v in v0..=v1 {
                for u in u0..=u1 {
                    let px = (v * w + u) as usize;
                    if t[px] < T_MIN {
                        continue;
                    }
                    let (du, dv) = (u as f64 + 0.5 - s.u, v as f64 + 0.5 - s.v);
                    let alpha = (OPACITY * (-0.5 * (du * du + dv * dv) / s.var).exp()).min(ALPHA_MAX);
                    if alpha < ALPHA_MIN {
                        continue;
                    }
                    let wgt = (t[px] * alpha) as f32;
                    for (a, &fk) in acc[px * c..(px + 1) * c].iter_mut().zip(feat) {
                        *a += wgt * fk;
                    }
                    depth[px] += t[px] * alpha * s.key;
                    t[px] *= 1.0 - alpha;
                }
            }
        }
        for px in 0..plane {
            let a = 1.0 - t[px];
            r.alpha[px] = a as f32;
            r.depth[px] = if a > 0.0 { (depth[px] / a) as f32 } else { 0.0 };
            for k in 0..c {
                r.features[k * plane + px] = acc[px * c + k];
            }
        }
    }
}

/// The BEV cell (row, column) of a world point seen by an agent at `agent` (None off the map).
pub fn bev_cell(agent: &Pose, p: Point3) -> Option<(usize, usize)> {
    let fwd = heading_direction(agent.heading);
    let right = heading_direction(agent.heading - std::f64::consts::FRAC_PI_2);
    let (dx, dz) = (p[0] - agent.position[0], p[2] - agent.position[2]);
    let half = BEV_SIZE as f64 / 2.0;
    let col = (half + (dx * right[0] + dz * right[2]) / BEV_CELL).floor();
    let row = (half - (dx * fwd[0] + dz * fwd[2]) / BEV_CELL).floor();
    (row >= 0.0 && col >= 0.0 && row < BEV_SIZE as f64 && col < BEV_SIZE as f64).then_some((row as usize, col as usize))
}

/// Where in the BEV a point `forward` metres ahead and `right` metres right of the agent falls,
/// as continuous (row, column) coordinates (cell k covers [k, k + 1)).
pub fn bev_coords(forward: f64, right: f64) -> (f64, f64) {
    let half = BEV_SIZE as f64 / 2.0;
    (half - forward / BEV_CELL, half + right / BEV_CELL)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn one_point(p: Point3, feature: &[f32]) -> FeatureField {
        let mut f = FeatureField::new(feature.len());
        f.push(p, feature).unwrap();
        f
    }

    fn argmax_alpha(r: &Rendered) -> (usize, usize) {
        let i = (0..r.alpha.len()).max_by(|&a, &b| r.alpha[a].total_cmp(&r.alpha[b]).then(b.cmp(&a))).unwrap();
        (i / r.width, i % r.width)
    }

    #[test]
    fn a_point_lands_in_the_expected_bev_cell() {
        // agent at (1, 0, 2) facing -x (heading +90 degrees): a point 1 m ahead and 0.5 m to the
        // right is at world (0, 0.3, 2 - 0.5)
        let agent = Pose::new([1.0, 0.0, 2.0], FRAC_PI_2);
        let p = [0.0, 0.3, 1.5];
        let f = one_point(p, &[2.0, -1.0]);
        let bev = f.render_bev(&agent);
        // 1 m ahead = 20 cells above the centre line (96), 0.5 m right = 10 cells right of it
        assert_eq!(bev_cell(&agent, p), Some((76, 106)));
        // the point sits on the corner of four cells (exact multiples of 5 cm): the brightest
        // is the first of the four in row-major order, and all four show it equally
        let (row, col) = argmax_alpha(&bev);
        assert!((75..=76).contains(&row) && (105..=106).contains(&col), "({row}, {col})");
        let px = 76 * BEV_SIZE + 106;
        let a = bev.alpha[px];
        assert!(a > 0.5, "{a}");
        let plane = BEV_SIZE * BEV_SIZE;
        assert!((bev.features[px] - 2.0 * a).abs() < 1e-5 && (bev.features[plane + px] + a).abs() < 1e-5);
        assert!((bev.depth[px] - 0.3).abs() < 1e-5, "height {}", bev.depth[px]);
        // far from it nothing was observed
        assert_eq!(bev.alpha[10 * BEV_SIZE + 10], 0.0);
        assert!(bev.unobserved()[10 * BEV_SIZE + 10] && !bev.unobserved()[px]);
    }

    #[test]
    fn a_point_off_cell_corners_lands_in_one_cell_and_ceilings_are_left_out() {
        let agent = Pose::new([0.0, 0.0, 0.0], 0.0);
        // 2.025 m ahead (-z), 0.775 m left (-x): the centre of cell (55, 80)
        let p = [-0.775, 0.5, -2.025];
        let (r, c) = bev_coords(2.025, -0.775);
        assert!((r - 55.5).abs() < 1e-9 && (c - 80.5).abs() < 1e-9);
        let bev = one_point(p, &[1.0]).render_bev(&agent);
        assert_eq!(argmax_alpha(&bev), (55, 80));
        assert!((bev.alpha[55 * BEV_SIZE + 80] - ALPHA_MAX as f32).abs() < 1e-6);
        // 1.2 m above the agent: a ceiling for the BEV
        let bev = one_point([-0.775, 1.2, -2.025], &[1.0]).render_bev(&agent);
        assert!(bev.alpha.iter().all(|&a| a == 0.0));
    }

    #[test]
    fn a_point_lands_in_the_expected_panorama_pixel() {
        let intr = Intrinsics { width: 32, height: 32, hfov: FRAC_PI_2 };
        let cam = CameraPose { centre: [0.0, 1.25, 0.0], heading: 0.0 };
        // focal 16 px: a point 2 m ahead at x = 0.5625, 0.3125 m below the camera projects to
        // u = 16 + 16 x 0.5625 / 2 = 20.5, v = 16 + 16 x 0.3125 / 2 = 18.5: pixel (18, 20)'s centre
        let f = one_point([0.5625, 1.25 - 0.3125, -2.0], &[1.0, 3.0]);
        let views = f.render_panorama(&cam, &intr);
        assert_eq!(views.len(), 12);
        assert_eq!(argmax_alpha(&views[0]), (18, 20));
        let px = 18 * 32 + 20;
        assert!((views[0].alpha[px] - ALPHA_MAX as f32).abs() < 1e-6);
        assert!((views[0].depth[px] - 2.0).abs() < 1e-5);
        assert!((views[0].features[32 * 32 + px] - 3.0 * ALPHA_MAX as f32).abs() < 1e-5);
        // 15.7 degrees right of view 0's axis: view 1 (30 degrees right) sees it 14.3 degrees left
        // of its centre; view 10 (60 degrees left) not at all
        assert!(views[1].alpha.iter().any(|&a| a > 0.5));
        assert!(views[10].alpha.iter().all(|&a| a == 0.0));
        assert!(views[6].alpha.iter().all(|&a| a == 0.0), "behind the camera");
        let mask = views[0].unobserved();
        assert!(!mask[px] && mask[0] && mask[31 * 32 + 31]);
    }

    #[test]
    fn back_projection_puts_each_pixel_where_its_depth_says_and_renders_back_there() {
        let intr = Intrinsics { width: 8, height: 8, hfov: FRAC_PI_2 };
        let cam = CameraPose { centre: [1.0, 1.25, -3.0], heading: 0.7 };
        let depth = vec![2.0f32; 64 * 4];
        let feats: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let mut f = FeatureField::new(1);
        let out = f.add_view(&cam, intr.hfov, &DepthImage { width: 16, height: 16, metres: &depth, min: 0.0, max: 10.0 }, &FeatureImage { channels: 1, height: 8, width: 8, data: &feats }).unwrap();
        assert_eq!(out, AddOutcome { points: 64, invalid_pixels: 0 });
        // every point is 2 m along the optical axis
        let axis = heading_direction(0.7);
        for i in 0..f.len() {
            let p = f.position(i);
            let along = (p[0] - 1.0) * axis[0] + (p[2] + 3.0) * axis[2];
            assert!((along - 2.0).abs() < 1e-5, "{along}");
        }
        // rendered from the same camera, each pixel shows its own point blended with its
        // neighbours at the same depth (the low-pass widens a Gaussian to about 0.55 px)
        let r = f.render_view(&cam, &intr);
        for px in [0usize, 9, 27, 63] {
            assert!(r.alpha[px] > 0.9, "{px}: {}", r.alpha[px]);
            assert!((r.depth[px] - 2.0).abs() < 1e-3);
            let (row, col) = ((px / 8) as i64, (px % 8) as i64);
            let near: Vec<f32> = (-1..=1).flat_map(|dr| (-1..=1).map(move |dc| (row + dr, col + dc))).filter(|&(r, c)| (0..8).contains(&r) && (0..8).contains(&c)).map(|(r, c)| (r * 8 + c) as f32).collect();
            let shown = r.features[px] / r.alpha[px];
            let (lo, hi) = near.iter().fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
            assert!(shown >= lo && shown <= hi, "{px}: {shown} outside its neighbourhood {lo}..{hi}");
        }
        assert!(r.features[0] / r.alpha[0] < 0.5, "the first pixel's own point is composited first");
    }

    #[test]
    fn a_depth_image_without_valid_pixels_adds_nothing_and_is_counted() {
        let cam = CameraPose { centre: [0.0, 1.25, 0.0], heading: 0.0 };
        let feats = vec![1f32; 2 * 4 * 4];
        let mut f = FeatureField::new(2);
        // 0 (nothing) and the maximum (nothing in range), as the sensor reports them
        for d in [0.0f32, 10.0] {
            let depth = vec![d; 16];
            let out = f.add_view(&cam, FRAC_PI_2, &DepthImage { width: 4, height: 4, metres: &depth, min: 0.0, max: 10.0 }, &FeatureImage { channels: 2, height: 4, width: 4, data: &feats }).unwrap();
            assert_eq!(out, AddOutcome { points: 0, invalid_pixels: 16 });
        }
        assert!(f.is_empty() && f.memory_bytes() == 0);
        assert_eq!((f.observations, f.empty_observations), (2, 2));
        let views = f.render_panorama(&cam, &Intrinsics { width: 4, height: 4, hfov: FRAC_PI_2 });
        assert!(views.iter().all(|v| v.unobserved().iter().all(|&u| u)));
        // a wrongly sized image is an error, not an empty view
        let e = f.add_view(&cam, FRAC_PI_2, &DepthImage { width: 4, height: 4, metres: &[1.0; 3], min: 0.0, max: 10.0 }, &FeatureImage { channels: 2, height: 4, width: 4, data: &feats });
        assert!(matches!(e, Err(FieldError::DepthSize { .. })));
    }

    #[test]
    fn nearer_gaussians_cover_farther_ones() {
        let mut f = FeatureField::new(1);
        f.push([0.0, 1.25, -3.0], &[5.0]).unwrap();
        f.push([0.0, 1.25, -1.0], &[1.0]).unwrap();
        // 3 x 3 pixels: the optical axis passes through the centre pixel's centre
        let r = f.render_view(&CameraPose { centre: [0.0, 1.25, 0.0], heading: 0.0 }, &Intrinsics { width: 3, height: 3, hfov: FRAC_PI_2 });
        // the near point (alpha 0.99) leaves 1 % of the far one
        let px = 4;
        assert!((r.depth[px] - (0.99 + 0.01 * 0.99 * 3.0) / (1.0 - 0.01 * 0.01)).abs() < 1e-4, "{}", r.depth[px]);
        assert!((r.features[px] - (0.99 + 0.01 * 0.99 * 5.0)).abs() < 1e-5, "{}", r.features[px]);
    }

    #[test]
    fn rendering_is_the_same_at_any_thread_count() {
        let mut f = FeatureField::new(3);
        for i in 0..500 {
            let a = i as f64 * 0.37;
            f.push([a.cos() * 2.0, 0.2 + (i % 7) as f64 * 0.2, a.sin() * 2.0], &[i as f32, 1.0, -(i as f32)]).unwrap();
        }
        let cam = CameraPose { centre: [0.0, 1.25, 0.0], heading: 0.3 };
        let intr = Intrinsics { width: 16, height: 16, hfov: FRAC_PI_2 };
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| f.render_panorama(&cam, &intr));
        let four = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap().install(|| f.render_panorama(&cam, &intr));
        assert_eq!(one, four);
    }
}

//! The Foxglove frame tree and camera calibrations that scene captures and run exports share
//! (docs/foxglove.md), so that Foxglove's 3D panel shows a scene upright and every image on its
//! camera.
//!
//! Frames, parent first:
//!
//! - [`ROOT_FRAME`] (`world`): z up, as Foxglove's 3D panel expects.
//! - [`WORLD_FRAME`] (`habitat_world`): Habitat's world (y up, -z ahead at heading 0), placed in
//!   the root by a rotation of +90 degrees about x, quaternion `[x, y, z, w] =
//!   [sqrt(1/2), 0, 0, sqrt(1/2)]` ([`HABITAT_IN_ROOT`]). It takes Habitat's (x, y, z) to the
//!   root's (x, -z, y): Habitat's up (+y) becomes +z, its heading-0 forward (-z) becomes +y.
//! - A base frame on the floor with Habitat's axes (`lattice_node` in captures, `agent` and `pano`
//!   in runs), and under it camera frames in Foxglove's optical convention (x right, y down, z
//!   ahead): a Habitat camera (x right, y up, looking along -z) turned by 180 degrees about its
//!   x axis ([`OPTICAL_IN_HABITAT_CAMERA`], quaternion `[1, 0, 0, 0]`).
//!
//! A camera frame's calibration ([`pinhole_calibration`]) is the pinhole model vln renders
//! with (`cubemap::pixel_ray`): square pixels, focal length `(width / 2) / tan(hfov / 2)`, and
//! the principal point at the image centre in the OpenCV/ROS convention Foxglove uses (pixel
//! centres at integer coordinates): `cx = (width - 1) / 2`, `cy = (height - 1) / 2`.

use super::channels::WORLD_FRAME;
use super::cubemap::CubeFace;
use super::mcap_io::timestamp;
use crate::geometry::Point3;
use foxglove::messages::{CameraCalibration, FrameTransform, Quaternion, Vector3};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use std::f64::consts::FRAC_1_SQRT_2;

/// The root of the tree: z up.
pub const ROOT_FRAME: &str = "world";
/// The frame of a capture's lattice node: the node's floor position, Habitat's axes.
pub const LATTICE_NODE_FRAME: &str = "lattice_node";

/// Rotation of [`WORLD_FRAME`] in [`ROOT_FRAME`], `[x, y, z, w]`: +90 degrees about x.
pub const HABITAT_IN_ROOT: [f64; 4] = [FRAC_1_SQRT_2, 0.0, 0.0, FRAC_1_SQRT_2];
/// Rotation of an optical camera frame (x right, y down, z ahead) in the Habitat camera frame
/// (x right, y up, looking along -z), `[x, y, z, w]`: 180 degrees about x.
pub const OPTICAL_IN_HABITAT_CAMERA: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

/// A cube face's optical frame: `cube_<face>` (the frame id of its images in a capture).
pub fn face_frame(face: CubeFace) -> String {
    format!("cube_{}", face.name())
}

/// One transform: `child`'s origin at `translation` in `parent`, rotated by `rotation` `[x, y,
/// z, w]`.
pub fn transform(t_ns: u64, parent: &str, child: &str, translation: Point3, rotation: [f64; 4]) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(t_ns)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 { x: translation[0], y: translation[1], z: translation[2] }),
        rotation: Some(Quaternion { x: rotation[0], y: rotation[1], z: rotation[2], w: rotation[3] }),
    }
}

/// `world -> habitat_world`.
pub fn root_transform(t_ns: u64) -> FrameTransform {
    transform(t_ns, ROOT_FRAME, WORLD_FRAME, [0.0; 3], HABITAT_IN_ROOT)
}

/// A quaternion's components snapped to the exact values rotations by multiples of 90 degrees
/// have (0, +-1/2, +-sqrt(1/2), +-1), so that the files hold the same bytes on every platform.
fn snap(v: f64) -> f64 {
    for exact in [0.0, 0.5, FRAC_1_SQRT_2, 1.0] {
        if (v.abs() - exact).abs() < 1e-12 {
            return exact.copysign(v) + 0.0;
        }
    }
    v
}

fn to_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    // One of q and -q, the same rotation: w >= 0 (and the first nonzero of x, y, z positive
    // when w is 0), so that equal rotations are written equally.
    let c = q.coords;
    let mut v = [c[0], c[1], c[2], c[3]];
    let first = [v[3], v[0], v[1], v[2]].into_iter().find(|x| x.abs() > 1e-12).unwrap_or(1.0);
    if first < 0.0 {
        v.iter_mut().for_each(|x| *x = -*x);
    }
    v.map(snap)
}

fn from_xyzw(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// The rotation of the optical frame of a Habitat-convention camera whose axes, in its parent
/// frame, are the columns of `camera_to_parent`.
pub fn optical_rotation(camera_to_parent: &Matrix3<f64>) -> [f64; 4] {
    let cam = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*camera_to_parent));
    to_xyzw(&(cam * from_xyzw(OPTICAL_IN_HABITAT_CAMERA)))
}

/// The optical frame of a forward camera turned by `yaw` (radians, about Habitat's +y,
/// counter-clockwise seen from above, as headings are).
pub fn yawed_camera_rotation(yaw: f64) -> [f64; 4] {
    optical_rotation(&super::cubemap::yaw(yaw))
}

/// `parent -> cube_<face>` for the six faces, `sensor_height` above the parent's origin.
pub fn cube_face_transforms(t_ns: u64, parent: &str, sensor_height: f64) -> Vec<FrameTransform> {
    super::cubemap::FACES.iter().map(|&f| transform(t_ns, parent, &face_frame(f), [0.0, sensor_height, 0.0], optical_rotation(&f.camera_to_world()))).collect()
}

/// The calibration of a `width x height` pinhole camera with horizontal field of view `hfov`
/// (radians), as vln renders it: no distortion, square pixels, centred principal point.
pub fn pinhole_calibration(t_ns: u64, frame_id: &str, width: u32, height: u32, hfov: f64) -> CameraCalibration {
    let f = (width as f64 / 2.0) / (hfov / 2.0).tan();
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    CameraCalibration {
        timestamp: Some(timestamp(t_ns)),
        frame_id: frame_id.into(),
        width,
        height,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::cubemap::{pixel_ray, FACES};
    use nalgebra::Vector3 as V3;

    fn rotate(q: [f64; 4], v: V3<f64>) -> V3<f64> {
        from_xyzw(q) * v
    }

    #[test]
    fn habitat_up_is_root_up_and_forward_is_root_y() {
        assert!((rotate(HABITAT_IN_ROOT, V3::new(0.0, 1.0, 0.0)) - V3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((rotate(HABITAT_IN_ROOT, V3::new(0.0, 0.0, -1.0)) - V3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((rotate(HABITAT_IN_ROOT, V3::new(1.0, 0.0, 0.0)) - V3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn face_optical_axes_look_where_the_face_looks() {
        // Optical +z is the face's viewing direction, optical +y is the face image's down.
        for face in FACES {
            let q = optical_rotation(&face.camera_to_world());
            let m = face.camera_to_world();
            let ahead = m * V3::new(0.0, 0.0, -1.0);
            let down = m * V3::new(0.0, -1.0, 0.0);
            assert!((rotate(q, V3::new(0.0, 0.0, 1.0)) - ahead).norm() < 1e-12, "{face:?}");
            assert!((rotate(q, V3::new(0.0, 1.0, 0.0)) - down).norm() < 1e-12, "{face:?}");
            // Snapped exactly: unit norm to the last bit of the snapped values.
            assert!(q.iter().all(|v| [0.0, 0.5, FRAC_1_SQRT_2, 1.0].contains(&v.abs())), "{face:?} {q:?}");
        }
        assert_eq!(optical_rotation(&CubeFace::Front.camera_to_world()), OPTICAL_IN_HABITAT_CAMERA);
    }

    #[test]
    fn calibration_projects_vln_pixel_rays_back_to_their_pixels() {
        let (w, h, hfov) = (224u32, 160u32, 63f64.to_radians());
        let c = pinhole_calibration(0, "cam", w, h, hfov);
        for (u, v) in [(0, 0), (223, 159), (17, 101)] {
            // vln's ray in the Habitat camera frame, then in the optical frame (y and z negated)
            let r = pixel_ray(u, v, w, h, hfov);
            let (x, y, z) = (r.x, -r.y, -r.z);
            let pu = c.k[0] * x / z + c.k[2];
            let pv = c.k[4] * y / z + c.k[5];
            assert!((pu - u as f64).abs() < 1e-9 && (pv - v as f64).abs() < 1e-9, "({u},{v}) -> ({pu},{pv})");
        }
    }

    #[test]
    fn yawed_camera_at_zero_is_the_optical_flip() {
        assert_eq!(yawed_camera_rotation(0.0), OPTICAL_IN_HABITAT_CAMERA);
        let q = yawed_camera_rotation(std::f64::consts::FRAC_PI_2);
        // turned left: looking along -x
        assert!((rotate(q, V3::new(0.0, 0.0, 1.0)) - V3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
    }
}

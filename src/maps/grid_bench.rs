//! `vln bench grid`: OVL-MAP's grid map on a synthetic corridor: the time of one update (256 x
//! 256 depth, 112 x 112 features of D = 512 and 64, pixel stride 1 and 2; best and median of 20,
//! and the thread's CPU time, which other jobs on a shared machine do not inflate), and the
//! memory of a 15-step walk at 3 cm over 25 x 25 m against the dense worst case.

use super::grid::{back_project, dense_bytes, Camera, FeatureImage, GridConfig, GridMap, UpdateStats};
use crate::format::cubemap::{pixel_ray, yaw};
use crate::geometry::Pose;
use crate::profile::SensorProfile;

/// z-depth image of a box corridor seen from `pose`: floor y = 0, ceiling 2.6, walls
/// x = -1.5 and +1.5, far wall z = -12 (the camera at 1.25 m, facing -z).
fn corridor_depth(c: &Camera, pose: &Pose) -> Vec<f32> {
    let k = c.intrinsics;
    let (w, h) = (k.width, k.height);
    let cam_y = pose.position[1] + c.sensor_height;
    let mut out = vec![0f32; (w * h) as usize];
    for v in 0..h {
        for u in 0..w {
            let r = yaw(pose.heading) * pixel_ray(u, v, w, h, 2.0 * (k.cx / k.fx).atan());
            let mut t = f64::INFINITY;
            let mut hit = |num: f64, den: f64| {
                if den.abs() > 1e-12 && num / den > 0.0 {
                    t = t.min(num / den);
                }
            };
            hit(0.0 - cam_y, r.y);
            hit(2.6 - cam_y, r.y);
            hit(-1.5 - pose.position[0], r.x);
            hit(1.5 - pose.position[0], r.x);
            hit(-12.0 - pose.position[2], r.z);
            // the ray's camera z is -1, so t is the z-depth
            out[(v * w + u) as usize] = if t.is_finite() { (t as f32).min(c.max_depth as f32) } else { c.max_depth as f32 };
        }
    }
    out
}

/// CPU time this thread has run, ms (/proc/thread-self/schedstat): unlike wall time it
/// does not count the time other jobs on a shared machine held the cores.
fn thread_cpu_ms() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? / 1e6)
}

/// The figures, one line each.
pub fn measure() -> Vec<String> {
    let mut lines = Vec::new();
    use std::time::Instant;
    let profile = SensorProfile::r2r_ce();
    let c = Camera::depth_of(&profile).unwrap();
    let (fh, fw) = (112, 112);
    for d in [512usize, 64] {
        let feats: Vec<f32> = (0..d * fh * fw).map(|i| ((i * 2_654_435_761) % 1000) as f32 / 1000.0 - 0.5).collect();
        let fi = FeatureImage { channels: d, height: fh, width: fw, data: &feats };
        let instr: Vec<f32> = (0..d).map(|i| (i % 7) as f32 - 3.0).collect();
        for stride in [1usize, 2] {
            let cfg = GridConfig { size_m: 25.0, resolution: 0.03, dim: d, stride, ..Default::default() };
            let mut map = GridMap::new(cfg, [0.0; 3]).unwrap();
            let pose = Pose::new([0.0; 3], 0.0);
            let depth = corridor_depth(&c, &pose);
            // warm-up, then the best and median of 20 updates of the same frame (the best
            // is the least disturbed by other jobs on the machine)
            map.update(&c, &pose, &depth, &fi, &instr).unwrap();
            let mut times = Vec::new();
            let mut stats = UpdateStats::default();
            let cpu0 = thread_cpu_ms();
            for _ in 0..20 {
                let t0 = Instant::now();
                stats = map.update(&c, &pose, &depth, &fi, &instr).unwrap();
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            let cpu = thread_cpu_ms().zip(cpu0).map_or(f64::NAN, |(b, a)| (b - a) / 20.0);
            let mut bp = f64::INFINITY;
            for _ in 0..20 {
                let t0 = Instant::now();
                back_project(&c, &pose, &depth, stride).unwrap();
                bp = bp.min(t0.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            let (best, median) = (times[0], times[times.len() / 2]);
            lines.push(format!(
                "update 256x256 depth, {fh}x{fw}x{d} features, stride {stride}: wall best {best:.2} ms, median {median:.2} ms, thread CPU {cpu:.2} ms (back-projection alone, wall best {bp:.2} ms); {} points, {} in map, {} cells",
                stats.points, stats.in_map, stats.cells_updated
            ));
        }
        // 15 forward steps of 0.25 m down the corridor, one update per step
        let cfg = GridConfig { size_m: 25.0, resolution: 0.03, dim: d, ..Default::default() };
        let mut map = GridMap::new(cfg, [0.0; 3]).unwrap();
        let t0 = Instant::now();
        for step in 0..15 {
            let pose = Pose::new([0.0, 0.0, -0.25 * step as f64], 0.0);
            map.update(&c, &pose, &corridor_depth(&c, &pose), &fi, &instr).unwrap();
        }
        let tr = map.trace();
        lines.push(format!(
            "15-step walk at 3 cm / 25 m, D = {d}: {} observed cells, {} of {} tiles, memory {} bytes ({:.1} MiB) + {} bytes of frame buffers, dense {} bytes ({:.2} GiB), {:.1} ms for the walk (depth rendering included)",
            tr["observed_cells"],
            tr["tiles_allocated"],
            tr["tiles_total"],
            map.memory_bytes(),
            map.memory_bytes() as f64 / (1u64 << 20) as f64,
            map.scratch_bytes(),
            dense_bytes(25.0, 0.03, d),
            dense_bytes(25.0, 0.03, d) as f64 / (1u64 << 30) as f64,
            t0.elapsed().as_secs_f64() * 1e3
        ));
        let (_, mask) = map.egocentric_tokens(&Pose::new([0.0, 0.0, -3.5], 0.0), 20).unwrap();
        let t0 = Instant::now();
        for _ in 0..10 {
            map.egocentric_tokens(&Pose::new([0.0, 0.0, -3.5], 0.0), 20).unwrap();
        }
        lines.push(format!("egocentric_tokens G = 20, D = {d}: {:.2} ms, {} tokens set; frontier {} cells", t0.elapsed().as_secs_f64() * 1e2, mask.iter().sum::<i64>(), map.frontier().len()));
    }
    lines
}

//! The Rust DTW ports against PyPI fastdtw 0.3.4 and an exact DTW written in Python
//! (scripts/check_dtw.py), on seeded random 3-D trajectories.

use crate::support;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vln::geometry::Point3;
use vln::metrics::dtw::{dtw, fastdtw};

/// Agent-like walk (0.25 m steps, occasional turns, repeated positions), uniform noise, or
/// points on a coarse integer lattice (many exactly tied costs, to exercise tie-breaking).
fn trajectory(rng: &mut ChaCha8Rng, len: usize, kind: usize) -> Vec<Point3> {
    let mut p = [rng.random_range(-5.0..5.0), rng.random_range(-0.2..0.2), rng.random_range(-5.0..5.0)];
    let mut heading: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    (0..len)
        .map(|_| match kind {
            0 => {
                if rng.random_bool(0.3) {
                    heading += rng.random_range(-1.6..1.6);
                }
                if rng.random_bool(0.8) {
                    p = [p[0] + 0.25 * heading.cos(), p[1], p[2] + 0.25 * heading.sin()];
                }
                p
            }
            1 => [rng.random_range(-4.0..4.0), rng.random_range(-1.0..1.0), rng.random_range(-4.0..4.0)],
            2 => [rng.random_range(0..4) as f64, 0.0, rng.random_range(0..4) as f64],
            _ => [rng.random_range(0..3) as f64, 0.0, 0.0],
        })
        .collect()
}

#[test]
fn dtw_matches_fastdtw_package() {
    let mut rng = ChaCha8Rng::seed_from_u64(20240601);
    let mut pairs = Vec::new();
    for k in 0..300 {
        let kind = k % 4;
        // Short series hit fastdtw's base case (len < radius + 2) and odd-length coarsening.
        let (lx, ly) = if k < 30 { (1 + k % 6, 1 + (k / 6) % 5) } else { (rng.random_range(1..=100), rng.random_range(1..=60)) };
        pairs.push((trajectory(&mut rng, lx, kind), trajectory(&mut rng, ly, kind)));
    }
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("pairs.json");
    let json = serde_json::json!({ "pairs": pairs.iter().map(|(x, y)| serde_json::json!({"x": x, "y": y})).collect::<Vec<_>>() });
    std::fs::write(&input, serde_json::to_vec(&json).unwrap()).unwrap();
    let script = support::repo_root().join("scripts/check_dtw.py");
    let out = support::run_python(&script, &[input.to_str().unwrap()]);
    let parsed: serde_json::Value = serde_json::from_str(&out).unwrap();
    let results = parsed["results"].as_array().unwrap();
    assert_eq!(results.len(), pairs.len());
    let mut approximate = 0;
    for (k, ((x, y), r)) in pairs.iter().zip(results).enumerate() {
        let (py_fast, py_pkg, py_exact) = (r["fastdtw"].as_f64().unwrap(), r["pkg_dtw"].as_f64().unwrap(), r["dtw"].as_f64().unwrap());
        let (fast, exact) = (fastdtw(x, y, 1), dtw(x, y));
        assert!((fast - py_fast).abs() <= 1e-9, "pair {k} ({}x{}): fastdtw {fast} vs package {py_fast}", x.len(), y.len());
        assert!((exact - py_exact).abs() <= 1e-9, "pair {k}: exact {exact} vs python {py_exact}");
        assert!((exact - py_pkg).abs() <= 1e-9, "pair {k}: exact {exact} vs fastdtw.dtw {py_pkg}");
        if fast > exact + 1e-9 {
            approximate += 1;
        }
    }
    // The comparison is only meaningful if fastdtw actually departs from exact DTW somewhere.
    assert!(approximate > 10, "fastdtw was exact on {} of {} pairs", pairs.len() - approximate, pairs.len());
}

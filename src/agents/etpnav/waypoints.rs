//! Waypoint heatmap post-processing, exactly as ETPNav does it
//! (Policy_ViewSelection_ETP.py, mode "waypoint", and waypoint_pred/utils.py `nms`):
//!
//! 1. the predictor's logits (120 angles x 12 distances) are rolled by HEATMAP_OFFSET = 5 rows
//!    so that row 0 points straight ahead (the contract's raw row `view*10 + k` starts 15
//!    degrees left of view `view`'s centre; ETPNav's TRM_net does this roll inside the network);
//! 2. softmax over all 1440 cells (f32, as torch);
//! 3. circular padding of one row on each side of the angle axis (122 x 12);
//! 4. greedy NMS, `max_predictions = 5`, `sigma = (7.0, 5.0)`; `neighborhoods` applies
//!    sigma[0] to x (the distance axis, 12 wide) and sigma[1] to y (the angle axis), so the
//!    window is +-7 distance bins by +-5 angle bins. ETPNav's quirks, kept because its
//!    predictor and planner were trained and evaluated with them:
//!    * `circular_x=True` wraps the **distance** axis, not the angle axis:
//!      x_diff = min(|x - x_mu|, |x - x_mu + 12|), so every nearer distance bin is always
//!      suppressed and farther bins only up to +7;
//!    * y = ix / 12 is true division (a float), so the angle window is rows
//!      [y_mu - 5, y_mu + 5] around a fractional centre: 11 rows for a peak in distance
//!      column 0, rows r-4..r+5 otherwise;
//!    * suppression does not wrap around the angle axis beyond the single padding row;
//!    * the padding rows are copies, so a peak in real row 119 (or 0) is found twice: first
//!      in padding row 0 (or real row 0, whose copy in padding row 121 is out of the window),
//!      and the copy in a padding row uses up one of the 5 picks and is dropped in step 5;
//!    * when everything is suppressed, torch.max returns index 0 (padding row 0, dropped);
//!    * ties: the first maximum in row-major order wins (torch's CPU argmax);
//! 5. padding rows dropped; the peaks come out in row-major order (`nonzero()`), angle index
//!    a (3 degrees each, clockwise from straight ahead) and distance index d ((d+1) x 0.25 m).
//!
//! Decoding (`cand_angles`, `estimate_cand_pos`): the counter-clockwise angle is
//! 2 pi - a * 2 pi / 120, the world position is position + distance x heading_direction(heading +
//! angle_cc); the clockwise view index is ((a + 5) // 10) mod 12 and the counter-clockwise one
//! (12 - (a + 5) // 10) mod 12.

use crate::geometry::{heading_direction, Point3};
use std::f64::consts::TAU;

pub const NUM_ANGLES: usize = 120;
pub const NUM_DISTANCES: usize = 12;
pub use crate::agents::perception::NUM_VIEWS;
pub const HEATMAP_OFFSET: usize = 5;
pub const MAX_PREDICTIONS: usize = 5;
/// (x = distance, y = angle), as ETPNav passes `sigma=(7.0, 5.0)`.
pub const NMS_SIGMA: (f32, f32) = (7.0, 5.0);
pub const DISTANCE_STEP: f64 = 0.25;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Angle row, clockwise from straight ahead, 3 degrees per row.
    pub angle: usize,
    /// Distance column: (distance + 1) x 0.25 m.
    pub distance: usize,
    pub prob: f32,
}

/// Raw predictor rows (row = view*10 + k, from 15 degrees left of each view's centre) ->
/// rows clockwise from straight ahead.
pub fn roll(raw: &[f32]) -> Vec<f32> {
    let mut out = vec![0f32; NUM_ANGLES * NUM_DISTANCES];
    for i in 0..NUM_ANGLES {
        let src = (i + HEATMAP_OFFSET) % NUM_ANGLES;
        out[i * NUM_DISTANCES..(i + 1) * NUM_DISTANCES].copy_from_slice(&raw[src * NUM_DISTANCES..(src + 1) * NUM_DISTANCES]);
    }
    out
}

/// Softmax over all cells in f32 (max subtracted first, as torch does).
pub fn softmax(x: &[f32]) -> Vec<f32> {
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = x.iter().map(|v| (v - m).exp()).collect();
    let s: f32 = e.iter().sum();
    e.into_iter().map(|v| v / s).collect()
}

/// One row of circular padding on each side of the angle axis: (122 x 12).
pub fn pad_circular(p: &[f32]) -> Vec<f32> {
    let w = NUM_DISTANCES;
    let mut out = Vec::with_capacity((NUM_ANGLES + 2) * w);
    out.extend_from_slice(&p[(NUM_ANGLES - 1) * w..]);
    out.extend_from_slice(p);
    out.extend_from_slice(&p[..w]);
    out
}

/// ETPNav's `nms` on one (rows x cols) map: the flat indices it keeps (a set, in pick order,
/// repeated picks once).
pub fn nms(map: &[f32], rows: usize, cols: usize, max_predictions: usize, sigma: (f32, f32)) -> Vec<usize> {
    let mut supp = map.to_vec();
    let mut picked: Vec<usize> = Vec::new();
    for _ in 0..max_predictions {
        let mut ix = 0;
        for (i, &v) in supp.iter().enumerate() {
            if v > supp[ix] {
                ix = i;
            }
        }
        if !picked.contains(&ix) {
            picked.push(ix);
        }
        let y_mu = ix as f32 / cols as f32;
        let x_mu = (ix % cols) as f32;
        for r in 0..rows {
            let yd = r as f32 - y_mu;
            if yd.abs() > sigma.1 {
                continue;
            }
            for c in 0..cols {
                let xd = c as f32 - x_mu;
                let xd = xd.abs().min((xd + cols as f32).abs());
                if xd <= sigma.0 {
                    supp[r * cols + c] = 0.0;
                }
            }
        }
    }
    picked
}

/// The full post-processing of one (120 x 12) raw logit map into peaks, row-major.
pub fn peaks(raw_logits: &[f32]) -> Vec<Peak> {
    if raw_logits.len() != NUM_ANGLES * NUM_DISTANCES {
        return Vec::new();
    }
    let probs = softmax(&roll(raw_logits));
    peaks_from_probs(&probs)
}

/// Steps 3-5 on an already rolled and normalised (120 x 12) map.
pub fn peaks_from_probs(probs: &[f32]) -> Vec<Peak> {
    let padded = pad_circular(probs);
    let mut kept: Vec<usize> = nms(&padded, NUM_ANGLES + 2, NUM_DISTANCES, MAX_PREDICTIONS, NMS_SIGMA)
        .into_iter()
        .filter(|&ix| {
            let r = ix / NUM_DISTANCES;
            // padding rows dropped; a kept cell whose probability underflowed to 0 is not a
            // peak for `nonzero()` either
            (1..=NUM_ANGLES).contains(&r) && padded[ix] != 0.0
        })
        .collect();
    kept.sort_unstable();
    kept.into_iter()
        .map(|ix| Peak { angle: ix / NUM_DISTANCES - 1, distance: ix % NUM_DISTANCES, prob: padded[ix] })
        .collect()
}

/// A candidate waypoint relative to the agent, with both of ETPNav's angle conventions.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Waypoint {
    /// Clockwise angle from straight ahead, radians in [0, 2 pi).
    pub angle_cw: f64,
    /// ETPNav's `cand_angles`: 2 pi - angle_cw, radians in (0, 2 pi].
    pub angle_cc: f64,
    pub distance: f64,
    /// Index of the view it falls in, clockwise order (the predictor's).
    pub view_cw: usize,
    /// The same view in counter-clockwise order (the planner's).
    pub view_cc: usize,
    pub position: Point3,
}

/// Clockwise view index of a clockwise angle row.
pub fn view_cw_of_row(a: usize) -> usize {
    ((a + 5) / 10) % NUM_VIEWS
}

/// Counter-clockwise view index of a clockwise angle row.
pub fn view_cc_of_row(a: usize) -> usize {
    (NUM_VIEWS - (a + 5) / 10) % NUM_VIEWS
}

/// A peak in world coordinates: `heading` is the heading of view 0 (straight ahead).
pub fn decode(peak: &Peak, position: Point3, heading: f64) -> Waypoint {
    let angle_cw = peak.angle as f64 / NUM_ANGLES as f64 * TAU;
    let distance = (peak.distance + 1) as f64 * DISTANCE_STEP;
    waypoint_at(angle_cw, distance, view_cw_of_row(peak.angle), view_cc_of_row(peak.angle), position, heading)
}

pub fn waypoint_at(angle_cw: f64, distance: f64, view_cw: usize, view_cc: usize, position: Point3, heading: f64) -> Waypoint {
    let angle_cc = TAU - angle_cw;
    let f = heading_direction(heading + angle_cc);
    Waypoint {
        angle_cw,
        angle_cc,
        distance,
        view_cw,
        view_cc,
        position: [position[0] + distance * f[0], position[1], position[2] + distance * f[2]],
    }
}

/// The view order convention: the predictor takes views clockwise from straight ahead
/// (view i at heading - i x 30 degrees); the planner takes them counter-clockwise (view j at
/// heading + j x 30 degrees). ETPNav's flip: cc[0] = cw[0], cc[j] = cw[12 - j].
pub fn cw_to_cc<T: Clone>(cw: &[T]) -> Vec<T> {
    let n = cw.len();
    (0..n).map(|j| cw[(n - j) % n].clone()).collect()
}

/// Heading offset of clockwise view i.
pub fn cw_view_offset(i: usize) -> f64 {
    -(i as f64) * TAU / NUM_VIEWS as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::wrap_angle;

    const W: usize = NUM_DISTANCES;

    /// A rolled probability-like map: `base` everywhere, the given cells raised.
    fn map(cells: &[(usize, usize, f32)]) -> Vec<f32> {
        let mut m = vec![0.0001f32; NUM_ANGLES * W];
        for &(a, d, v) in cells {
            m[a * W + d] = v;
        }
        m
    }

    #[test]
    fn roll_puts_straight_ahead_in_row_zero() {
        // raw row 5 = view 0, bin 5 (0..3 degrees right of the centre)
        let mut raw = vec![0f32; NUM_ANGLES * W];
        raw[5 * W + 3] = 1.0;
        raw[4 * W] = 2.0; // 3 degrees left of straight ahead -> rolled row 119
        let r = roll(&raw);
        assert_eq!(r[3], 1.0);
        assert_eq!(r[119 * W], 2.0);
    }

    #[test]
    fn single_peak_in_each_quadrant() {
        // peaks at 45, 135, 225, 315 degrees clockwise, far enough apart not to suppress each other
        for (a, d) in [(15usize, 3usize), (45, 7), (75, 0), (105, 11)] {
            let p = peaks_from_probs(&map(&[(a, d, 0.5)]));
            // the peak, plus other cells picked after it from the flat remainder
            assert!(p.iter().any(|x| x.angle == a && x.distance == d), "{a},{d}: {p:?}");
            assert!(p.len() <= MAX_PREDICTIONS);
        }
        // a heatmap with exactly four clear peaks, one per quadrant, gives exactly those: the
        // fifth pick is the first cell of the flat remainder, padding row 0, dropped
        let m = map(&[(15, 3, 0.3), (45, 7, 0.25), (75, 2, 0.2), (105, 9, 0.15)]);
        let p = peaks_from_probs(&m);
        assert_eq!(p.len(), 4);
        let got: Vec<(usize, usize)> = p.iter().map(|x| (x.angle, x.distance)).collect();
        for want in [(15, 3), (45, 7), (75, 2), (105, 9)] {
            assert!(got.contains(&want), "{got:?}");
        }
        // row-major order
        assert!(got.windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn decoding_angles_distances_and_positions() {
        let pos = [1.0, 0.5, 2.0];
        // heading 0 faces -z; row 30 = 90 degrees clockwise = to the right (+x)
        let w = decode(&Peak { angle: 30, distance: 7, prob: 1.0 }, pos, 0.0);
        assert!((w.distance - 2.0).abs() < 1e-12);
        assert!((w.angle_cw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((w.angle_cc - 1.5 * std::f64::consts::PI).abs() < 1e-12);
        assert!((w.position[0] - 3.0).abs() < 1e-9 && (w.position[2] - 2.0).abs() < 1e-9 && w.position[1] == 0.5);
        assert_eq!((w.view_cw, w.view_cc), (3, 9));
        // row 0: straight ahead, 0.25 m; ETPNav's cc angle is 2 pi there
        let w = decode(&Peak { angle: 0, distance: 0, prob: 1.0 }, pos, 0.0);
        assert!((w.position[2] - 1.75).abs() < 1e-9 && (w.position[0] - 1.0).abs() < 1e-9);
        assert_eq!((w.view_cw, w.view_cc), (0, 0));
        // row 90 (270 clockwise = left) with the agent turned left by 90 degrees: faces +z
        let w = decode(&Peak { angle: 90, distance: 3, prob: 1.0 }, pos, std::f64::consts::FRAC_PI_2);
        assert!((w.position[2] - 3.0).abs() < 1e-9 && (w.position[0] - 1.0).abs() < 1e-9, "{:?}", w.position);
        // view boundaries: rows 115..119 and 0..4 are view 0
        assert_eq!(view_cw_of_row(4), 0);
        assert_eq!(view_cw_of_row(5), 1);
        assert_eq!(view_cw_of_row(115), 0);
        assert_eq!(view_cc_of_row(5), 11);
        assert_eq!(view_cc_of_row(114), 1);
    }

    #[test]
    fn two_peaks_inside_one_window_keep_only_the_higher() {
        // 4 angle rows and 3 distance bins apart: inside +-5 x +-7
        let m = map(&[(40, 4, 0.4), (44, 7, 0.3)]);
        let p = peaks_from_probs(&m);
        assert!(p.iter().any(|x| (x.angle, x.distance) == (40, 4)));
        assert!(!p.iter().any(|x| (x.angle, x.distance) == (44, 7)));
        // 6 rows apart: outside the angle window, both kept
        let m = map(&[(40, 4, 0.4), (46, 4, 0.3)]);
        let p = peaks_from_probs(&m);
        assert!(p.iter().any(|x| (x.angle, x.distance) == (46, 4)));
    }

    #[test]
    fn angle_window_is_asymmetric_from_the_fractional_row() {
        // peak at column 3: y = r + 3/12, so row r-5 is outside the window, row r+5 inside
        let m = map(&[(40, 3, 0.4), (35, 3, 0.3), (45, 3, 0.2)]);
        let got: Vec<(usize, usize)> = peaks_from_probs(&m).iter().map(|x| (x.angle, x.distance)).collect();
        assert!(got.contains(&(35, 3)), "{got:?}");
        assert!(!got.contains(&(45, 3)), "{got:?}");
        // at column 0 the window is symmetric: both r-5 and r+5 suppressed
        let m = map(&[(40, 0, 0.4), (35, 0, 0.3), (45, 0, 0.2)]);
        let got: Vec<(usize, usize)> = peaks_from_probs(&m).iter().map(|x| (x.angle, x.distance)).collect();
        assert!(!got.contains(&(35, 0)) && !got.contains(&(45, 0)), "{got:?}");
    }

    #[test]
    fn distance_axis_wraps_so_nearer_bins_are_always_suppressed() {
        // a peak at distance 11 suppresses distance 0 of the same row (|0 - 11 + 12| = 1)
        let m = map(&[(60, 11, 0.4), (60, 0, 0.3)]);
        let got: Vec<(usize, usize)> = peaks_from_probs(&m).iter().map(|x| (x.angle, x.distance)).collect();
        assert!(!got.contains(&(60, 0)), "{got:?}");
        // a peak at distance 0 leaves bins 8..11 alone
        let m = map(&[(60, 0, 0.4), (60, 8, 0.3)]);
        let got: Vec<(usize, usize)> = peaks_from_probs(&m).iter().map(|x| (x.angle, x.distance)).collect();
        assert!(got.contains(&(60, 8)), "{got:?}");
    }

    #[test]
    fn peak_in_a_padding_row_costs_a_pick_and_is_dropped() {
        // a peak in the last real row appears first in padding row 0 (dropped) and then in
        // real row 119 (kept); the first pick's window (padded rows 0..5) suppresses real rows
        // 0..4, not 119
        let m = map(&[(119, 5, 0.5), (2, 5, 0.3), (60, 2, 0.2), (90, 2, 0.1), (30, 2, 0.05)]);
        let padded = pad_circular(&m);
        let picks = nms(&padded, NUM_ANGLES + 2, W, MAX_PREDICTIONS, NMS_SIGMA);
        assert_eq!(picks[0], 5); // padding row 0
        assert_eq!(picks[1], 120 * W + 5); // real row 119
        let got: Vec<(usize, usize)> = peaks_from_probs(&m).iter().map(|x| (x.angle, x.distance)).collect();
        // row 2 was suppressed by the padding copy; only 4 real peaks out of 5 picks
        assert_eq!(got, vec![(30, 2), (60, 2), (90, 2), (119, 5)]);
    }

    #[test]
    fn peak_in_row_zero_wastes_a_pick_on_padding_row_121() {
        let m = map(&[(0, 4, 0.5), (60, 2, 0.2)]);
        let padded = pad_circular(&m);
        let picks = nms(&padded, NUM_ANGLES + 2, W, MAX_PREDICTIONS, NMS_SIGMA);
        assert_eq!(picks[0], W + 4); // real row 0 (padded row 1) comes first in flat order
        assert_eq!(picks[1], 121 * W + 4); // its copy in the bottom padding row
        let got: Vec<(usize, usize)> = peaks_from_probs(&m).iter().map(|x| (x.angle, x.distance)).collect();
        assert!(got.contains(&(0, 4)) && got.contains(&(60, 2)));
    }

    #[test]
    fn all_suppressed_picks_index_zero() {
        // a uniform map: the first pick is index 0 (padding row 0, dropped)
        let m = vec![1.0 / 1440.0; NUM_ANGLES * W];
        let padded = pad_circular(&m);
        let picks = nms(&padded, NUM_ANGLES + 2, W, MAX_PREDICTIONS, NMS_SIGMA);
        assert_eq!(picks[0], 0);
        assert!(peaks_from_probs(&m).len() <= MAX_PREDICTIONS);
    }

    #[test]
    fn softmax_then_nms_from_raw_logits() {
        let mut raw = vec![0f32; NUM_ANGLES * W];
        // straight ahead (rolled row 0 = raw row 5), distance bin 7
        raw[5 * W + 7] = 20.0;
        let p = peaks(&raw);
        assert!(p.iter().any(|x| (x.angle, x.distance) == (0, 7)));
        let top = p.iter().find(|x| (x.angle, x.distance) == (0, 7)).unwrap();
        assert!(top.prob > 0.99);
        assert!(peaks(&[0.0; 3]).is_empty());
    }

    #[test]
    fn view_order_convention() {
        let cw: Vec<usize> = (0..12).collect();
        let cc = cw_to_cc(&cw);
        assert_eq!(cc, vec![0, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1]);
        // cc view j sits at +30j degrees, which is clockwise view 12-j at -30(12-j) degrees
        for j in 0..12 {
            let h_cc = j as f64 * TAU / 12.0;
            let h_cw = cw_view_offset(cc[j]);
            assert!(wrap_angle(h_cc - h_cw).abs() < 1e-9);
        }
        // a waypoint's cc view index addresses the same view as its cw index
        for a in 0..NUM_ANGLES {
            assert_eq!(cc[view_cc_of_row(a)], view_cw_of_row(a));
        }
    }
}

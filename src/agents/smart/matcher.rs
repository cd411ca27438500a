//! The Node-Landmark Matcher (Section 3.3.2): CLIP text embeddings of the landmarks ("A photo
//! of [landmark]", the paper's prompt) against the memory nodes' image embeddings. The
//! similarity matrix S (nodes x landmarks) is one dense product of the L2-normalised
//! embeddings (faer); `P(v_i | l_j)` is the softmax over nodes of `scale * S_ij` (CLIP's
//! logit scale, 100, our choice: the paper names the probability but not its temperature); each
//! landmark's node is the most probable one. (The oracle matcher, in the agent, takes the nodes
//! geodesically nearest the ground-truth path's viewpoints and the goal instead.)

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// The paper's prompt around a landmark (Section 3.3.2).
pub fn prompt(landmark: &str) -> String {
    format!("A photo of {landmark}")
}

/// CLIP's learned logit scale, used as the softmax temperature of `P(v | l)`.
pub const LOGIT_SCALE: f64 = 100.0;

fn unit_rows(rows: &[Vec<f32>], dim: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(rows.len() * dim);
    for r in rows {
        let n = r.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>().sqrt();
        out.extend(r.iter().map(|&v| if n > 0.0 { v as f64 / n } else { 0.0 }));
    }
    out
}

/// Cosine similarities, nodes x landmarks. Every row must have width `dim`.
pub fn similarity(nodes: &[Vec<f32>], landmarks: &[Vec<f32>], dim: usize) -> Result<Mat<f64>, String> {
    if let Some(r) = nodes.iter().chain(landmarks).find(|r| r.len() != dim) {
        return Err(format!("an embedding has {} values, expected {dim}", r.len()));
    }
    let (n, l) = (nodes.len(), landmarks.len());
    let a = unit_rows(nodes, dim);
    let b = unit_rows(landmarks, dim);
    let mut s = Mat::<f64>::zeros(n, l);
    if n > 0 && l > 0 {
        // S = A B^T with A (n x D) and B (l x D) row-major, i.e. B^T is B read column-major.
        matmul(s.as_mut(), Accum::Replace, MatRef::from_row_major_slice(&a, n, dim), MatRef::from_column_major_slice(&b, dim, l), 1.0, Par::Seq);
    }
    Ok(s)
}

/// `P(v_i | l_j)` for every node i of column j (softmax over nodes, stable).
pub fn node_probabilities(s: &Mat<f64>, scale: f64) -> Mat<f64> {
    let (n, l) = (s.nrows(), s.ncols());
    let mut p = Mat::<f64>::zeros(n, l);
    for j in 0..l {
        let max = (0..n).map(|i| s[(i, j)]).fold(f64::NEG_INFINITY, f64::max);
        let z: f64 = (0..n).map(|i| (scale * (s[(i, j)] - max)).exp()).sum();
        for i in 0..n {
            p[(i, j)] = (scale * (s[(i, j)] - max)).exp() / z;
        }
    }
    p
}

/// The most probable node of each landmark and its probability (ties: the lower index).
pub fn best_nodes(p: &Mat<f64>) -> Vec<(usize, f64)> {
    (0..p.ncols())
        .filter_map(|j| (0..p.nrows()).map(|i| (i, p[(i, j)])).fold(None, |best: Option<(usize, f64)>, (i, v)| if best.is_none_or(|(_, b)| v > b) { Some((i, v)) } else { best }))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn similarity_is_cosine_and_probabilities_pick_the_closest_node() {
        let nodes = vec![vec![1.0, 0.0], vec![0.0, 2.0], vec![1.0, 1.0]];
        let marks = vec![vec![0.0, 1.0], vec![3.0, 0.1]];
        let s = similarity(&nodes, &marks, 2).unwrap();
        assert!((s[(0, 0)] - 0.0).abs() < 1e-12 && (s[(1, 0)] - 1.0).abs() < 1e-12);
        assert!((s[(2, 0)] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        let p = node_probabilities(&s, LOGIT_SCALE);
        for j in 0..2 {
            let total: f64 = (0..3).map(|i| p[(i, j)]).sum();
            assert!((total - 1.0).abs() < 1e-12);
        }
        let best = best_nodes(&p);
        assert_eq!((best[0].0, best[1].0), (1, 0));
        // With scale 0 every node is as likely: the tie goes to node 0.
        assert_eq!(best_nodes(&node_probabilities(&s, 0.0))[0], (0, 1.0 / 3.0));
        assert!(similarity(&nodes, &[vec![1.0]], 2).is_err());
        assert_eq!(prompt("kitchen desk"), "A photo of kitchen desk");
    }
}

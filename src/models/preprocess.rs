//! Image preprocessing for the encoders: bilinear resize and per-encoder normalisation.

use super::error::{ModelError, Result};
use super::tensor::Tensor;

// CLIP's published constants, kept digit for digit
#[allow(clippy::excessive_precision)]
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
#[allow(clippy::excessive_precision)]
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_58, 0.275_777_11];
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// VLN-CE's depth sensor range: depth is clipped to [0, 10] m and divided by 10.
pub const DEPTH_MAX_M: f32 = 10.0;

/// Bilinear resize of a row-major `channels`-interleaved image (half-pixel centres, edge clamp,
/// as `cv2.resize(INTER_LINEAR)` and torchvision's `antialias=False`).
pub fn resize_bilinear(src: &[f32], w: usize, h: usize, c: usize, ow: usize, oh: usize) -> Result<Vec<f32>> {
    if src.len() != w * h * c || w == 0 || h == 0 {
        return Err(ModelError::Invalid(format!("image of {w}x{h}x{c} needs {} values, got {}", w * h * c, src.len())));
    }
    if w == ow && h == oh {
        return Ok(src.to_vec());
    }
    let mut out = vec![0f32; ow * oh * c];
    let sx = w as f32 / ow as f32;
    let sy = h as f32 / oh as f32;
    let axis = |o: usize, s: f32, n: usize| {
        let f = ((o as f32 + 0.5) * s - 0.5).max(0.0);
        let i0 = (f.floor() as usize).min(n - 1);
        let i1 = (i0 + 1).min(n - 1);
        (i0, i1, f - i0 as f32)
    };
    for y in 0..oh {
        let (y0, y1, fy) = axis(y, sy, h);
        for x in 0..ow {
            let (x0, x1, fx) = axis(x, sx, w);
            for k in 0..c {
                let p = |yy: usize, xx: usize| src[(yy * w + xx) * c + k];
                let top = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                let bot = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                out[(y * ow + x) * c + k] = top * (1.0 - fy) + bot * fy;
            }
        }
    }
    Ok(out)
}

/// rgb8 (row-major, interleaved) -> normalised CHW floats at `size` x `size`.
pub fn rgb_to_chw(rgb: &[u8], w: usize, h: usize, size: usize, mean: [f32; 3], std: [f32; 3]) -> Result<Vec<f32>> {
    let f: Vec<f32> = rgb.iter().map(|&v| v as f32 / 255.0).collect();
    let r = resize_bilinear(&f, w, h, 3, size, size)?;
    let n = size * size;
    let mut out = vec![0f32; 3 * n];
    for i in 0..n {
        for k in 0..3 {
            out[k * n + i] = (r[i * 3 + k] - mean[k]) / std[k];
        }
    }
    Ok(out)
}

/// Views as the CLIP image tower's `rgb` input (N,3,224,224).
pub fn clip_image_batch(views: &[(&[u8], usize, usize)]) -> Result<Tensor> {
    image_batch(views, CLIP_MEAN, CLIP_STD)
}

/// Views as LSeg's `rgb` input (N,3,224,224): LSeg normalises with mean = std = 0.5.
pub fn lseg_batch(views: &[(&[u8], usize, usize)]) -> Result<Tensor> {
    image_batch(views, [0.5; 3], [0.5; 3])
}

/// Views as the ImageNet-normalised `rgb` input of dinov2 / semantic_encoder (N,3,224,224).
pub fn imagenet_batch(views: &[(&[u8], usize, usize)]) -> Result<Tensor> {
    image_batch(views, IMAGENET_MEAN, IMAGENET_STD)
}

fn image_batch(views: &[(&[u8], usize, usize)], mean: [f32; 3], std: [f32; 3]) -> Result<Tensor> {
    let mut data = Vec::with_capacity(views.len() * 3 * 224 * 224);
    for (rgb, w, h) in views {
        data.extend(rgb_to_chw(rgb, *w, *h, 224, mean, std)?);
    }
    Tensor::f32(vec![views.len(), 3, 224, 224], data)
}

/// Depth in metres -> the DD-PPO encoder's input: 256x256, clipped to [0,10] m, /10, (256*256).
/// Missing depth (0) stays 0, as VLN-CE's sensor reports it.
pub fn depth_to_ddppo(depth_m: &[f32], w: usize, h: usize) -> Result<Vec<f32>> {
    let r = resize_bilinear(depth_m, w, h, 1, 256, 256)?;
    Ok(r.into_iter().map(|d| if d.is_finite() { d.clamp(0.0, DEPTH_MAX_M) / DEPTH_MAX_M } else { 0.0 }).collect())
}

/// Views as the depth encoder's `depth` input (N,256,256,1).
pub fn depth_batch(views: &[(&[f32], usize, usize)]) -> Result<Tensor> {
    let mut data = Vec::with_capacity(views.len() * 256 * 256);
    for (d, w, h) in views {
        data.extend(depth_to_ddppo(d, *w, *h)?);
    }
    Tensor::f32(vec![views.len(), 256, 256, 1], data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_identity_and_constant() {
        let img: Vec<f32> = (0..12).map(|v| v as f32).collect();
        assert_eq!(resize_bilinear(&img, 2, 2, 3, 2, 2).unwrap(), img);
        let c = vec![0.25f32; 5 * 7];
        assert!(resize_bilinear(&c, 5, 7, 1, 13, 3).unwrap().iter().all(|&v| (v - 0.25).abs() < 1e-7));
    }

    #[test]
    fn resize_matches_half_pixel_bilinear() {
        // 2x1 -> 4x1: centres at 0.25 px steps, clamped at the edges
        let out = resize_bilinear(&[0.0, 1.0], 2, 1, 1, 4, 1).unwrap();
        assert_eq!(out, vec![0.0, 0.25, 0.75, 1.0]);
    }

    #[test]
    fn clip_normalisation() {
        let rgb = vec![255u8; 4 * 4 * 3];
        let chw = rgb_to_chw(&rgb, 4, 4, 224, CLIP_MEAN, CLIP_STD).unwrap();
        assert_eq!(chw.len(), 3 * 224 * 224);
        let want = (1.0 - CLIP_MEAN[1]) / CLIP_STD[1];
        assert!((chw[224 * 224 + 5] - want).abs() < 1e-6);
    }

    #[test]
    fn depth_is_clipped_and_scaled() {
        let d = depth_to_ddppo(&[0.0, 5.0, 12.0, f32::NAN], 4, 1).unwrap();
        assert_eq!(d.len(), 256 * 256);
        assert!(d.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(depth_to_ddppo(&[1.0; 3], 2, 2).is_err());
    }
}

//! Post-processing of SPEC §5: a left-right consistency check, a 5×5
//! median filter of its mask, and filling of the failed pixels from the
//! nearest valid one on the left (else on the right). Disparities are
//! `N×1×H×W` (or `N×H×W`); masks hold 1 (valid) and 0 (failed) in the
//! disparity's element type.

use autograd::{no_grad, Var};
use tensor::Tensor;

/// Threshold of the left-right check, in pixels.
pub const LR_THRESHOLD: f64 = 1.0;
/// Side of the median filter applied to the mask.
pub const MEDIAN_SIZE: usize = 5;

/// (batch·channels, H, W) of a disparity-shaped tensor.
fn planes(t: &Tensor, op: &str) -> (usize, usize, usize) {
    let s = t.shape();
    assert!(
        s.len() >= 2,
        "{op}: expected an N×1×H×W or N×H×W map, got shape {s:?}"
    );
    let (h, w) = (s[s.len() - 2], s[s.len() - 1]);
    (t.numel() / (h * w).max(1), h, w)
}

/// 1 where the left disparity agrees with the right one seen through it,
/// |D_L − warp(D_R, D_L, −1)| ≤ threshold; 0 where the check fails.
pub fn left_right_mask(disp_left: &Tensor, disp_right: &Tensor, threshold: f64) -> Tensor {
    assert_eq!(
        disp_left.shape(),
        disp_right.shape(),
        "left_right_mask: left disparity {:?}, right disparity {:?}",
        disp_left.shape(),
        disp_right.shape()
    );
    // warp takes N×C×H×W maps: view every plane as a batch item.
    let (n, h, w) = planes(disp_left, "left_right_mask");
    let as4 = |t: &Tensor| Var::constant(t.reshape(&[n, 1, h, w]));
    let seen = no_grad(|| as4(disp_right).warp(&as4(disp_left), -1.0).value());
    let ok: Vec<f64> = disp_left
        .to_vec_f64()
        .iter()
        .zip(seen.to_vec_f64())
        .map(|(a, b)| f64::from((a - b).abs() <= threshold))
        .collect();
    Tensor::from_vec(ok, disp_left.shape()).to_dtype(disp_left.dtype())
}

/// Median filter of a 0/1 mask over `size`×`size` windows (odd size); the
/// border is replicated (as OpenCV's `medianBlur`), so every window holds
/// size² values and the median of a binary window is its majority.
pub fn median_filter_mask(mask: &Tensor, size: usize) -> Tensor {
    assert!(
        !size.is_multiple_of(2),
        "median_filter_mask: window side {size} is not odd"
    );
    let (planes_n, h, w) = planes(mask, "median_filter_mask");
    let m = mask.to_vec_f64();
    let r = (size / 2) as isize;
    let majority = size * size / 2 + 1;
    let mut out = vec![0.0; m.len()];
    for p in 0..planes_n {
        let plane = &m[p * h * w..(p + 1) * h * w];
        for y in 0..h {
            for x in 0..w {
                let mut ones = 0;
                for dy in -r..=r {
                    let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                    for dx in -r..=r {
                        let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                        ones += usize::from(plane[yy * w + xx] != 0.0);
                    }
                }
                out[p * h * w + y * w + x] = f64::from(ones >= majority);
            }
        }
    }
    Tensor::from_vec(out, mask.shape()).to_dtype(mask.dtype())
}

/// Each pixel where `valid` is 0 takes the disparity of the first valid
/// pixel found moving left along its row, or, with none there, moving
/// right. A row without any valid pixel is left as it is.
pub fn fill_invalid(disp: &Tensor, valid: &Tensor) -> Tensor {
    assert_eq!(
        disp.numel(),
        valid.numel(),
        "fill_invalid: disparity of shape {:?}, mask of shape {:?}",
        disp.shape(),
        valid.shape()
    );
    let (planes_n, h, w) = planes(disp, "fill_invalid");
    let d = disp.to_vec_f64();
    let v = valid.to_vec_f64();
    let mut out = d.clone();
    for row in 0..planes_n * h {
        let base = row * w;
        let ok = |x: usize| v[base + x] != 0.0;
        for x in (0..w).filter(|&x| !ok(x)) {
            let from = (0..x)
                .rev()
                .find(|&k| ok(k))
                .or_else(|| (x + 1..w).find(|&k| ok(k)));
            if let Some(k) = from {
                out[base + x] = d[base + k];
            }
        }
    }
    Tensor::from_vec(out, disp.shape()).to_dtype(disp.dtype())
}

/// SPEC §5 in full: the left-right check (threshold 1 px), the 5×5 median
/// of its mask, and the fill of the failed pixels of the left disparity.
pub fn postprocess(disp_left: &Tensor, disp_right: &Tensor) -> Tensor {
    let mask = left_right_mask(disp_left, disp_right, LR_THRESHOLD);
    let mask = median_filter_mask(&mask, MEDIAN_SIZE);
    fill_invalid(disp_left, &mask)
}

//! The horizontal warp of SPEC §3: sample an `N×C×H×W` map at
//! `(x + sign·D(x, y), y)` by linear interpolation along x, the sample
//! position clamped to `[0, W − 1]` (PyTorch's grid_sample with border
//! padding). Forward and both gradients; parallel over rows.

use num_traits::{One, Zero};

use crate::dtype::Element;
use crate::ops::par::build_chunks;
use crate::tensor::Tensor;

/// Where column `x` samples: the left neighbour `x0`, the fraction towards
/// `x0 + 1`, and whether the position lies strictly inside `(0, W − 1)`.
/// A clamped position samples one pixel exactly and passes no gradient to
/// the disparity (as grid_sample's border clamp).
#[inline(always)]
fn sample<T: Element>(x: usize, d: T, sign: T, last: T, w: usize) -> (usize, T, bool) {
    let p = T::from_f64_lossy(x as f64) + sign * d;
    if p > T::zero() && p < last {
        let x0 = p.to_f64_lossy() as usize;
        (x0, p - T::from_f64_lossy(x0 as f64), true)
    } else if p >= last {
        (w - 1, T::zero(), false)
    } else {
        (0, T::zero(), false)
    }
}

/// `(N, C, H, W)` after checking that `disp` is `N×1×H×W` for `img`.
fn layout(op: &str, img: &Tensor, disp: &Tensor) -> (usize, usize, usize, usize) {
    let s = img.shape();
    assert!(
        s.len() == 4 && disp.shape() == [s[0], 1, s[2], s[3]] && s[3] > 0,
        "{op}: image of shape {s:?} and disparity of shape {:?} (need N×C×H×W and N×1×H×W, W > 0)",
        disp.shape()
    );
    assert_eq!(
        img.dtype(),
        disp.dtype(),
        "{op}: image and disparity element types differ"
    );
    (s[0], s[1], s[2], s[3])
}

impl Tensor {
    /// Warp the image `self` by the disparity `disp` (`N×1×H×W`).
    pub fn warp(&self, disp: &Tensor, sign: f64) -> Tensor {
        let (_, c, h, w) = layout("warp", self, disp);
        #[cfg(feature = "cuda")]
        if let Some([img, d]) = crate::cuda::on_gpu("warp", [self, disp]) {
            let dims = [self.shape()[0], c, h, w];
            let out = crate::cuda::warp::warp(img, d, dims, sign);
            return Tensor::from_cuda(out, self.shape().to_vec());
        }
        crate::dispatch_dtype!(self.dtype(), T => {
            let img = self.as_slice::<T>();
            let d = disp.as_slice::<T>();
            let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
            let out = build_chunks(img.len(), w, 2 * img.len(), |r, row: &mut [T]| {
                let (n, y) = (r / (c * h), r % h);
                let src = &img[r * w..(r + 1) * w];
                let dr = &d[(n * h + y) * w..(n * h + y + 1) * w];
                for (x, (o, &dv)) in row.iter_mut().zip(dr).enumerate() {
                    let (x0, f, inside) = sample(x, dv, s, last, w);
                    let x1 = x0 + inside as usize;
                    *o = (T::one() - f) * src[x0] + f * src[x1];
                }
            });
            Tensor::from_vec(out, self.shape())
        })
    }

    /// Gradient of `warp` with respect to the image, given the output
    /// gradient `self`: each output's gradient is scattered to its two
    /// source pixels.
    pub fn warp_backward_image(&self, disp: &Tensor, sign: f64) -> Tensor {
        let (_, c, h, w) = layout("warp_backward_image", self, disp);
        #[cfg(feature = "cuda")]
        if let Some([g, d]) = crate::cuda::on_gpu("warp_backward_image", [self, disp]) {
            let dims = [self.shape()[0], c, h, w];
            let gi = crate::cuda::warp::warp_backward_image(g, d, dims, sign);
            return Tensor::from_cuda(gi, self.shape().to_vec());
        }
        crate::dispatch_dtype!(self.dtype(), T => {
            let g = self.as_slice::<T>();
            let d = disp.as_slice::<T>();
            let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
            let gi = build_chunks(g.len(), w, 2 * g.len(), |r, row: &mut [T]| {
                let (n, y) = (r / (c * h), r % h);
                let gr = &g[r * w..(r + 1) * w];
                let dr = &d[(n * h + y) * w..(n * h + y + 1) * w];
                for (x, (&gv, &dv)) in gr.iter().zip(dr).enumerate() {
                    let (x0, f, inside) = sample(x, dv, s, last, w);
                    row[x0] += (T::one() - f) * gv;
                    if inside {
                        row[x0 + 1] += f * gv;
                    }
                }
            });
            Tensor::from_vec(gi, self.shape())
        })
    }

    /// Gradient of `warp` with respect to the disparity, at image `self`,
    /// given the output gradient `g`: the slope of the interpolation times
    /// `sign`, summed over channels; zero where the position is clamped.
    pub fn warp_backward_disp(&self, disp: &Tensor, g: &Tensor, sign: f64) -> Tensor {
        let (_, c, h, w) = layout("warp_backward_disp", self, disp);
        assert_eq!(
            g.shape(),
            self.shape(),
            "warp_backward_disp: gradient of shape {:?} for image {:?}",
            g.shape(),
            self.shape()
        );
        assert_eq!(
            g.dtype(),
            self.dtype(),
            "warp_backward_disp: gradient and image element types differ"
        );
        #[cfg(feature = "cuda")]
        if let Some([img, d, gs]) = crate::cuda::on_gpu("warp_backward_disp", [self, disp, g]) {
            let dims = [self.shape()[0], c, h, w];
            let gd = crate::cuda::warp::warp_backward_disp(img, d, gs, dims, sign);
            return Tensor::from_cuda(gd, disp.shape().to_vec());
        }
        crate::dispatch_dtype!(self.dtype(), T => {
            let img = self.as_slice::<T>();
            let gs = g.as_slice::<T>();
            let d = disp.as_slice::<T>();
            let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
            let gd = build_chunks(d.len(), w, 3 * img.len(), |r, row: &mut [T]| {
                let (n, y) = (r / h, r % h);
                let dr = &d[r * w..(r + 1) * w];
                for (x, (o, &dv)) in row.iter_mut().zip(dr).enumerate() {
                    let (x0, _, inside) = sample(x, dv, s, last, w);
                    if !inside {
                        continue;
                    }
                    let mut acc = T::zero();
                    for ch in 0..c {
                        let base = ((n * c + ch) * h + y) * w;
                        acc += gs[base + x] * (img[base + x0 + 1] - img[base + x0]);
                    }
                    *o = acc * s;
                }
            });
            Tensor::from_vec(gd, disp.shape())
        })
    }
}

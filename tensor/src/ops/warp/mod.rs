//! The horizontal warp of SPEC §3: sample an `N×C×H×W` map at
//! `(x + sign·D(x, y), y)` by linear interpolation along x, the sample
//! position clamped to `[0, W − 1]` (PyTorch's grid_sample with border
//! padding). Forward and both gradients; parallel over rows.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;
mod slope;

use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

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
        match operands("warp", [self, disp]) {
            Operands::Cpu([img, d]) => crate::dispatch_dtype!(img.dtype(), T => Tensor::from_vec(
                cpu::warp(img.as_slice::<T>(), d.as_slice::<T>(), (c, h, w), sign),
                img.shape(),
            )),
            #[cfg(feature = "cuda")]
            Operands::Cuda([img, d]) => Tensor::from_cuda(
                cuda::warp(img, d, [self.shape()[0], c, h, w], sign),
                self.shape().to_vec(),
            ),
        }
    }

    /// Gradient of `warp` with respect to the image, given the output
    /// gradient `self`: each output's gradient is scattered to its two
    /// source pixels.
    pub fn warp_backward_image(&self, disp: &Tensor, sign: f64) -> Tensor {
        let (_, c, h, w) = layout("warp_backward_image", self, disp);
        match operands("warp_backward_image", [self, disp]) {
            Operands::Cpu([g, d]) => crate::dispatch_dtype!(g.dtype(), T => Tensor::from_vec(
                cpu::warp_backward_image(g.as_slice::<T>(), d.as_slice::<T>(), (c, h, w), sign),
                g.shape(),
            )),
            #[cfg(feature = "cuda")]
            Operands::Cuda([g, d]) => Tensor::from_cuda(
                cuda::warp_backward_image(g, d, [self.shape()[0], c, h, w], sign),
                self.shape().to_vec(),
            ),
        }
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
        match operands("warp_backward_disp", [self, disp, g]) {
            Operands::Cpu([img, d, g]) => {
                crate::dispatch_dtype!(img.dtype(), T => Tensor::from_vec(
                    cpu::warp_backward_disp(
                        img.as_slice::<T>(),
                        d.as_slice::<T>(),
                        g.as_slice::<T>(),
                        (c, h, w),
                        sign,
                    ),
                    d.shape(),
                ))
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([img, d, gs]) => Tensor::from_cuda(
                cuda::warp_backward_disp(img, d, gs, [self.shape()[0], c, h, w], sign),
                disp.shape().to_vec(),
            ),
        }
    }
}

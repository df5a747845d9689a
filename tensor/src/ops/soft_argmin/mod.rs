//! The disparity head's last step, fused: linear upsampling along the
//! level axis to `D` disparities, softmax over them of the negated cost,
//! and the expected disparity (soft argmin, SPEC §2).
//!
//! Input `N×L×H×W` (the cost already resized to full resolution in H and
//! W), output `N×1×H×W`. The `N×D×H×W` volume never exists: each pixel
//! interpolates its `D` costs from its `L` on the fly. With the bilinear
//! resize in front this is exactly the trilinear resize (the map is
//! separable) followed by the soft argmin, with a quarter of the memory
//! for `D = 4L`.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::dtype::Element;
use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

fn check_input(x: &Tensor, d: usize, op: &str) -> (usize, usize, usize, usize) {
    assert!(
        x.ndim() == 4 && x.dim(1) > 0 && d > 0,
        "{op}: expected an N×L×H×W cost with L > 0 and D > 0, got shape {:?} and D = {d}",
        x.shape()
    );
    let s = x.shape();
    (s[0], s[1], s[2], s[3])
}

impl Tensor {
    /// `Σ_d d·softmax_d(−up(x))` over `D = levels` disparities, where `up`
    /// interpolates the `L` levels of `x` (`N×L×H×W`) linearly to `D` with
    /// half-pixel centres. Returns `N×1×H×W`.
    pub fn depth_soft_argmin(&self, levels: usize) -> Tensor {
        let shape = check_input(self, levels, "depth_soft_argmin");
        let (n, _, h, w) = shape;
        match operands("depth_soft_argmin", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::forward_kernel(x.as_slice::<T>(), shape, levels)
                ));
                Tensor::from_cpu(data, vec![n, 1, h, w])
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                Tensor::from_cuda(cuda::forward(x, shape, levels), vec![n, 1, h, w])
            }
        }
    }

    /// Gradient of `depth_soft_argmin` with respect to its input `self`,
    /// given the output gradient `g` (`N×1×H×W`).
    pub fn depth_soft_argmin_backward(&self, g: &Tensor, levels: usize) -> Tensor {
        let shape = check_input(self, levels, "depth_soft_argmin_backward");
        let (n, _, h, w) = shape;
        assert!(
            g.shape() == [n, 1, h, w] && g.dtype() == self.dtype() && g.device() == self.device(),
            "depth_soft_argmin_backward: gradient {:?} ({}, {}) for input {:?} ({}, {})",
            g.shape(),
            g.dtype(),
            g.device(),
            self.shape(),
            self.dtype(),
            self.device()
        );
        match operands("depth_soft_argmin_backward", [self, g]) {
            Operands::Cpu([x, g]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::backward_kernel(x.as_slice::<T>(), g.as_slice::<T>(), shape, levels)
                ));
                Tensor::from_cpu(data, self.shape().to_vec())
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, gs]) => {
                Tensor::from_cuda(cuda::backward(x, gs, shape, levels), self.shape().to_vec())
            }
        }
    }
}

//! Softmax and log-softmax along a dimension, and their backward kernels.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::dtype::Element;
use crate::ops::dispatch::{operands, Operands};
use crate::shape::{normalize_dim, split3};
use crate::tensor::Tensor;

impl Tensor {
    fn softmax_impl(&self, dim: isize, log: bool) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "softmax");
        let (outer, r, inner) = split3(self.shape(), d, d + 1);
        let shape = self.shape().to_vec();
        match operands("softmax", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::softmax_kernel(x.as_slice::<T>(), outer, r, inner, log)));
                Tensor::from_cpu(data, shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => Tensor::from_cuda(cuda::softmax(x, outer, r, inner, log), shape),
        }
    }

    pub fn softmax(&self, dim: isize) -> Tensor {
        self.softmax_impl(dim, false)
    }

    pub fn log_softmax(&self, dim: isize) -> Tensor {
        self.softmax_impl(dim, true)
    }

    /// Gradient of softmax given its output `y = self` and upstream `g`:
    /// `y ⊙ (g − Σ g ⊙ y)`.
    pub fn softmax_backward(&self, g: &Tensor, dim: isize) -> Tensor {
        self.softmax_backward_impl(g, dim, false)
    }

    /// Gradient of log-softmax given its output `y = self` and upstream `g`:
    /// `g − exp(y) ⊙ Σ g`.
    pub fn log_softmax_backward(&self, g: &Tensor, dim: isize) -> Tensor {
        self.softmax_backward_impl(g, dim, true)
    }

    fn softmax_backward_impl(&self, g: &Tensor, dim: isize, log: bool) -> Tensor {
        let op = if log {
            "log_softmax_backward"
        } else {
            "softmax_backward"
        };
        assert!(
            g.shape() == self.shape() && g.dtype() == self.dtype() && g.device() == self.device(),
            "{op}: gradient {:?} ({}, {}) does not match the output {:?} ({}, {})",
            g.shape(),
            g.dtype(),
            g.device(),
            self.shape(),
            self.dtype(),
            self.device()
        );
        match operands(op, [self, g]) {
            Operands::Cpu([y, g]) if log => cpu::log_softmax_backward(y, g, dim),
            Operands::Cpu([y, g]) => cpu::softmax_backward(y, g, dim),
            #[cfg(feature = "cuda")]
            Operands::Cuda([y, gs]) => {
                let d = normalize_dim(dim, self.ndim(), op);
                let (outer, r, inner) = split3(self.shape(), d, d + 1);
                let dx = cuda::softmax_backward(y, gs, outer, r, inner, log);
                Tensor::from_cuda(dx, self.shape().to_vec())
            }
        }
    }
}

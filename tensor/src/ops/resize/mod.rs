//! Bilinear and trilinear resizing of `N×C×…` tensors (PyTorch's
//! `interpolate(mode="bilinear"/"trilinear")`), forward and backward.
//!
//! Linear interpolation is separable: the resize is one 1-D linear map per
//! spatial axis, applied one after the other. Each map is a short list of
//! (source index, weight) taps per output index; the backward pass applies
//! the transposed maps. Along inner axes a pass combines whole rows (SIMD
//! friendly); along the last axis it gathers within rows. Passes run in
//! parallel over rows.

pub(crate) mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

fn check_sizes(op: &str, input: &[usize], size: &[usize]) {
    assert!(
        input.len() == size.len() + 2,
        "{op}: input of shape {input:?} does not have {} spatial dimensions",
        size.len()
    );
    assert!(
        input[2..].iter().chain(size).all(|&s| s > 0),
        "{op}: cannot resize {input:?} to {size:?} (empty spatial dimension)"
    );
}

impl Tensor {
    /// Linear resize of the spatial dimensions of an `N×C×…` tensor to
    /// `size` (bilinear for two, trilinear for three). `align_corners`
    /// false: half-pixel centres (source coordinates clamped at 0);
    /// true: corner samples aligned.
    pub fn resize_linear(&self, size: &[usize], align_corners: bool) -> Tensor {
        check_sizes("resize", self.shape(), size);
        match operands("resize", [self]) {
            Operands::Cpu([x]) => cpu::resize(x, size, align_corners),
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                let y = cuda::resize(x, self.shape(), size, align_corners);
                let mut shape = self.shape()[..2].to_vec();
                shape.extend_from_slice(size);
                Tensor::from_cuda(y, shape)
            }
        }
    }

    /// Gradient of `resize_linear` for an input of shape `input_shape`,
    /// given the output gradient `self`.
    pub fn resize_linear_backward(&self, input_shape: &[usize], align_corners: bool) -> Tensor {
        assert!(
            self.ndim() == input_shape.len()
                && self.ndim() >= 2
                && self.shape()[..2] == input_shape[..2],
            "resize_backward: gradient of shape {:?} for input {:?}",
            self.shape(),
            input_shape
        );
        check_sizes("resize_backward", input_shape, &self.shape()[2..]);
        match operands("resize_backward", [self]) {
            Operands::Cpu([g]) => cpu::resize_backward(g, input_shape, align_corners),
            #[cfg(feature = "cuda")]
            Operands::Cuda([g]) => {
                let gx = cuda::resize_backward(g, input_shape, &self.shape()[2..], align_corners);
                Tensor::from_cuda(gx, input_shape.to_vec())
            }
        }
    }
}

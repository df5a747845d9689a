//! 2-D max and average pooling over `N×C×H×W` inputs, forward and
//! backward, with PyTorch's window geometry. Parallel over the `N·C` planes.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::descriptors::Pool2d;
use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

/// Where each output of `max_pool2d` found its maximum: the index within
/// its input plane, kept on the device of the input for the backward pass.
pub struct MaxPoolIndices(Indices);

enum Indices {
    Host(Vec<u32>),
    #[cfg(feature = "cuda")]
    Cuda(cuda::DeviceIndices),
}

impl MaxPoolIndices {
    pub fn len(&self) -> usize {
        match &self.0 {
            Indices::Host(v) => v.len(),
            #[cfg(feature = "cuda")]
            Indices::Cuda(d) => d.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The indices on the host (copied from the device if they live there).
    pub fn to_vec(&self) -> Vec<u32> {
        match &self.0 {
            Indices::Host(v) => v.clone(),
            #[cfg(feature = "cuda")]
            Indices::Cuda(d) => d.download(),
        }
    }

    fn device(&self) -> crate::Device {
        match &self.0 {
            Indices::Host(_) => crate::Device::Cpu,
            #[cfg(feature = "cuda")]
            Indices::Cuda(d) => crate::Device::Cuda(d.device().ordinal()),
        }
    }
}

impl Tensor {
    /// Max pooling of an `N×C×H×W` tensor (padding acts as −∞). Returns the
    /// output and, per output element, the index of its maximum within the
    /// input plane (the first maximum on ties).
    pub fn max_pool2d(
        &self,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> (Tensor, MaxPoolIndices) {
        let p = Pool2d::new("max_pool2d", self.shape(), kernel, stride, padding, false);
        assert!(
            p.in_plane() <= u32::MAX as usize,
            "max_pool2d: plane of {} values too large",
            p.in_plane()
        );
        match operands("max_pool2d", [self]) {
            Operands::Cpu([x]) => {
                let (y, idx) = cpu::max_pool2d(&p, x);
                (y, MaxPoolIndices(Indices::Host(idx)))
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                let (y, idx) = cuda::max_pool2d(x, &cuda::geom(&p));
                let y = Tensor::from_cuda(y, p.out_shape().to_vec());
                (y, MaxPoolIndices(Indices::Cuda(idx)))
            }
        }
    }

    /// Gradient of `max_pool2d` for an input of shape `input_shape`:
    /// each output's gradient goes to its maximum.
    #[allow(clippy::too_many_arguments)]
    pub fn max_pool2d_backward(
        &self,
        indices: &MaxPoolIndices,
        input_shape: &[usize],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Tensor {
        let p = Pool2d::new(
            "max_pool2d_backward",
            input_shape,
            kernel,
            stride,
            padding,
            false,
        );
        p.check_grad("max_pool2d_backward", self);
        assert_eq!(indices.len(), self.numel(), "max_pool2d_backward: indices");
        assert!(
            indices.device() == self.device(),
            "max_pool2d_backward: gradient on {} and indices on {}",
            self.device(),
            indices.device()
        );
        match (operands("max_pool2d_backward", [self]), &indices.0) {
            (Operands::Cpu([g]), Indices::Host(v)) => cpu::max_backward(&p, g, v),
            #[cfg(feature = "cuda")]
            (Operands::Cuda([g]), Indices::Cuda(idx)) => {
                let gx = cuda::max_pool2d_backward(g, idx, &cuda::geom(&p));
                Tensor::from_cuda(gx, p.in_shape().to_vec())
            }
            #[cfg(feature = "cuda")]
            _ => unreachable!("checked: the indices live on the gradient's device"),
        }
    }

    /// Average pooling of an `N×C×H×W` tensor. Padded zeros count in the
    /// divisor (PyTorch's count_include_pad); in ceil mode a window that
    /// overhangs the padded input divides by the count it holds.
    pub fn avg_pool2d(
        &self,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        ceil_mode: bool,
    ) -> Tensor {
        let p = Pool2d::new(
            "avg_pool2d",
            self.shape(),
            kernel,
            stride,
            padding,
            ceil_mode,
        );
        match operands("avg_pool2d", [self]) {
            Operands::Cpu([x]) => cpu::avg_pool2d(&p, x),
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                Tensor::from_cuda(cuda::avg_pool2d(x, &cuda::geom(&p)), p.out_shape().to_vec())
            }
        }
    }

    /// Gradient of `avg_pool2d` for an input of shape `input_shape`.
    pub fn avg_pool2d_backward(
        &self,
        input_shape: &[usize],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        ceil_mode: bool,
    ) -> Tensor {
        let p = Pool2d::new(
            "avg_pool2d_backward",
            input_shape,
            kernel,
            stride,
            padding,
            ceil_mode,
        );
        p.check_grad("avg_pool2d_backward", self);
        match operands("avg_pool2d_backward", [self]) {
            Operands::Cpu([g]) => cpu::avg_pool2d_backward(&p, g),
            #[cfg(feature = "cuda")]
            Operands::Cuda([g]) => Tensor::from_cuda(
                cuda::avg_pool2d_backward(g, &cuda::geom(&p)),
                p.in_shape().to_vec(),
            ),
        }
    }
}

//! Convolutions over 2 or 3 spatial dimensions (cross-correlation, as
//! PyTorch), their transposes, and the backward kernels of both.
//!
//! The transposed convolution (PyTorch's `conv_transpose`, weight
//! `C_in × C_out × kernel…`) is the adjoint of the convolution whose input
//! has the transposed output's shape and whose weight is the same tensor
//! read as `C_out' = C_in`, `C_in' = C_out`: its forward is that
//! convolution's input gradient, its input gradient that convolution's
//! forward, its weight gradient that convolution's weight gradient with the
//! roles of input and output gradient swapped.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;
#[cfg(test)]
mod tests;

use crate::descriptors::{ConvParams, Geometry};
use crate::dtype::Element;
use crate::ops::dispatch::{operands, same_dtype_and_device, Operands};
use crate::tensor::Tensor;

fn check_bias(op: &str, bias: Option<&Tensor>, channels: usize, x: &Tensor) {
    if let Some(b) = bias {
        assert_eq!(
            b.shape(),
            &[channels],
            "{op}: bias of shape {:?} for {channels} output channels",
            b.shape()
        );
        same_dtype_and_device(op, x, b);
    }
}

/// The GPU buffer of an optional operand (a bias) that `check_bias` found
/// on the device of the op's other operands.
#[cfg(feature = "cuda")]
fn gpu_bias(bias: Option<&Tensor>) -> Option<&crate::cuda::CudaStorage> {
    bias.map(|b| b.cuda_storage().expect("checked: one device"))
}

impl Tensor {
    /// Convolution (cross-correlation) of `self` (`N × C_in × spatial…`, 2
    /// or 3 spatial axes) with `weight` (`C_out × C_in × kernel…`), plus an
    /// optional per-channel `bias`.
    pub fn conv(&self, weight: &Tensor, bias: Option<&Tensor>, params: &ConvParams) -> Tensor {
        let op = conv_name(params);
        let g = Geometry::new(op, self.shape(), weight.shape(), params);
        same_dtype_and_device(op, self, weight);
        check_bias(op, bias, g.c_out, self);
        let shape = g.output_shape(params.spatial());
        match operands(op, [self, weight]) {
            Operands::Cpu([x, w]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(cpu::forward(
                    &g,
                    x.as_slice::<T>(),
                    w.as_slice::<T>(),
                    bias.map(|b| b.as_slice::<T>()),
                )));
                Tensor::from_cpu(data, shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, w]) => {
                let y = cuda::forward(x, w, gpu_bias(bias), &g, params.spatial());
                Tensor::from_cuda(y, shape)
            }
        }
    }

    pub fn conv2d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
    ) -> Tensor {
        self.conv(weight, bias, &ConvParams::new(&stride, &padding, &dilation))
    }

    pub fn conv3d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: [usize; 3],
        padding: [usize; 3],
        dilation: [usize; 3],
    ) -> Tensor {
        self.conv(weight, bias, &ConvParams::new(&stride, &padding, &dilation))
    }

    /// Gradient of a convolution with respect to its input of shape
    /// `input_shape`, given the output gradient `self`.
    pub fn conv_input_grad(
        &self,
        weight: &Tensor,
        input_shape: &[usize],
        params: &ConvParams,
    ) -> Tensor {
        let op = conv_name(params);
        let g = Geometry::new(op, input_shape, weight.shape(), params);
        check_grad_out(op, self, &g, params);
        same_dtype_and_device(op, self, weight);
        match operands(op, [self, weight]) {
            Operands::Cpu([gy, w]) => {
                let data = crate::dispatch_dtype!(gy.dtype(), T => T::into_storage(
                    cpu::input_grad(&g, gy.as_slice::<T>(), w.as_slice::<T>())
                ));
                Tensor::from_cpu(data, input_shape.to_vec())
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([gy, w]) => Tensor::from_cuda(
                cuda::input_grad(gy, w, &g, params.spatial()),
                input_shape.to_vec(),
            ),
        }
    }

    /// Gradient of a convolution of `self` (its input) with respect to a
    /// weight of shape `weight_shape`, given the output gradient `grad_out`.
    pub fn conv_weight_grad(
        &self,
        grad_out: &Tensor,
        weight_shape: &[usize],
        params: &ConvParams,
    ) -> Tensor {
        let op = conv_name(params);
        let g = Geometry::new(op, self.shape(), weight_shape, params);
        check_grad_out(op, grad_out, &g, params);
        same_dtype_and_device(op, self, grad_out);
        match operands(op, [self, grad_out]) {
            Operands::Cpu([x, gy]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::weight_grad(&g, x.as_slice::<T>(), gy.as_slice::<T>())
                ));
                Tensor::from_cpu(data, weight_shape.to_vec())
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, gy]) => Tensor::from_cuda(
                cuda::weight_grad(x, gy, &g, params.spatial()),
                weight_shape.to_vec(),
            ),
        }
    }

    /// Gradient of a per-channel bias, given the output gradient `self`
    /// (`N × C × spatial…`): its sum over every axis but the channel one.
    pub fn conv_bias_grad(&self) -> Tensor {
        assert!(
            self.ndim() >= 2,
            "conv_bias_grad: gradient of shape {:?} has no channel axis",
            self.shape()
        );
        let (n, c) = (self.shape()[0], self.shape()[1]);
        let vol: usize = self.shape()[2..].iter().product();
        match operands("conv_bias_grad", [self]) {
            Operands::Cpu([gy]) => {
                let data = crate::dispatch_dtype!(gy.dtype(), T => T::into_storage(
                    cpu::channel_sums(gy.as_slice::<T>(), n, c, vol)));
                Tensor::from_cpu(data, vec![c])
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([gy]) => Tensor::from_cuda(cuda::bias_grad(gy, n, c, vol), vec![c]),
        }
    }

    /// Transposed convolution of `self` (`N × C_in × spatial…`, 2 or 3
    /// spatial axes) by `weight` (`C_in × C_out × kernel…`), output padding
    /// added at the high end of each axis, plus an optional bias.
    pub fn conv_transpose(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        params: &ConvParams,
        output_padding: &[usize],
    ) -> Tensor {
        let op = if params.spatial() == 2 {
            "conv_transpose2d"
        } else {
            "conv_transpose3d"
        };
        let g = Geometry::transposed(op, self.shape(), weight.shape(), params, output_padding);
        same_dtype_and_device(op, self, weight);
        check_bias(op, bias, g.c_in, self);
        let mut shape = vec![g.batch, g.c_in];
        shape.extend_from_slice(&g.input[3 - params.spatial()..]);
        match operands(op, [self, weight]) {
            Operands::Cpu([x, w]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(cpu::transpose(
                    &g,
                    x.as_slice::<T>(),
                    w.as_slice::<T>(),
                    bias.map(|b| b.as_slice::<T>()),
                )));
                Tensor::from_cpu(data, shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, w]) => {
                let y = cuda::transpose(x, w, gpu_bias(bias), &g, params.spatial());
                Tensor::from_cuda(y, shape)
            }
        }
    }

    pub fn conv_transpose3d(
        &self,
        weight: &Tensor,
        bias: Option<&Tensor>,
        stride: [usize; 3],
        padding: [usize; 3],
        output_padding: [usize; 3],
    ) -> Tensor {
        let params = ConvParams::new(&stride, &padding, &[1; 3]);
        self.conv_transpose(weight, bias, &params, &output_padding)
    }
}

fn conv_name(p: &ConvParams) -> &'static str {
    if p.spatial() == 2 {
        "conv2d"
    } else {
        "conv3d"
    }
}

fn check_grad_out(op: &str, grad_out: &Tensor, g: &Geometry, p: &ConvParams) {
    let want = g.output_shape(p.spatial());
    assert_eq!(
        grad_out.shape(),
        &want[..],
        "{op}: output gradient of shape {:?}, expected {want:?}",
        grad_out.shape()
    );
}

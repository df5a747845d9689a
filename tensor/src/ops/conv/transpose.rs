//! Transposed convolution (PyTorch's `conv_transpose`, weight
//! `C_in × C_out × kernel…`). It is the adjoint of the convolution whose
//! input has the transposed output's shape and whose weight is the same
//! tensor read as `C_out' = C_in`, `C_in' = C_out`: its forward is that
//! convolution's input gradient, its input gradient that convolution's
//! forward, its weight gradient that convolution's weight gradient with the
//! roles of input and output gradient swapped.

use super::{backward, check_bias, ConvParams, Geometry};
use crate::dtype::Element;
use crate::tensor::Tensor;

impl Geometry {
    /// The geometry of the convolution adjoint to the transposed
    /// convolution of an input of shape `input` by `weight`.
    pub fn transposed(
        op: &str,
        input: &[usize],
        weight: &[usize],
        p: &ConvParams,
        output_padding: &[usize],
    ) -> Geometry {
        let s = p.spatial();
        assert!(
            input.len() == s + 2 && weight.len() == s + 2 && output_padding.len() == s,
            "{op}: input {input:?}, weight {weight:?} and output padding {output_padding:?} do not fit {s} spatial axes"
        );
        assert_eq!(
            input[1], weight[0],
            "{op}: input {input:?} has {} channels but weight {weight:?} expects {}",
            input[1], weight[0]
        );
        let mut out_shape = vec![input[0], weight[1]];
        for a in 0..s {
            assert!(
                output_padding[a] < p.stride[a],
                "{op}: output padding {output_padding:?} must be smaller than the stride {:?}",
                p.stride
            );
            let full = (input[2 + a].max(1) - 1) * p.stride[a]
                + p.dilation[a] * (weight[2 + a].max(1) - 1)
                + output_padding[a]
                + 1;
            assert!(
                input[2 + a] > 0 && weight[2 + a] > 0 && full > 2 * p.padding[a],
                "{op}: input {input:?} with weight {weight:?}, padding {:?} gives an empty output",
                p.padding
            );
            out_shape.push(full - 2 * p.padding[a]);
        }
        let g = Geometry::new(op, &out_shape, weight, p);
        debug_assert_eq!(g.output_shape(s)[2..], input[2..]);
        g
    }
}

impl Tensor {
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
        super::assert_same_dtype(op, self, weight);
        check_bias(op, bias, g.c_in, self);
        let mut shape = vec![g.batch, g.c_in];
        shape.extend_from_slice(&g.input[3 - params.spatial()..]);
        #[cfg(feature = "cuda")]
        if let Some(x) = self.cuda_storage() {
            let y = crate::cuda::conv::transpose(
                x,
                super::gpu(weight),
                bias.map(super::gpu),
                &g,
                params.spatial(),
            );
            return Tensor::from_cuda(y, shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => {
            let mut y = backward::conv_input_grad(&g, self.as_slice::<T>(), weight.as_slice::<T>());
            if let Some(b) = bias {
                let vol = g.in_vol();
                for (i, plane) in y.chunks_mut(vol.max(1)).enumerate() {
                    let bv = b.as_slice::<T>()[i % g.c_in];
                    plane.iter_mut().for_each(|v| *v += bv);
                }
            }
            T::into_storage(y)
        });
        Tensor::from_cpu(data, shape)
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

//! Convolutions over 2 or 3 spatial dimensions (cross-correlation, as
//! PyTorch), their transposes, and the backward kernels of both.
//!
//! One implementation serves both ranks: a 2-D problem is a 3-D one with a
//! unit depth axis. Every kernel works on tiles of output positions: a tile's
//! columns (`vol2col`) fill a bounded scratch buffer that feeds faer's GEMM,
//! and the input gradient scatters a tile's column gradient back (`col2vol`).
//! The full column matrix never exists.
//!
//! - `forward.rs`: y = W · cols(x) (+ b), tiles in parallel;
//! - `backward.rs`: the input gradient (Wᵀ · gy, then col2vol) in parallel over
//!   images × channel groups, and the weight gradient (gy · cols(x)ᵀ) summed
//!   over fixed chunks of tiles;
//! - `transpose.rs`: conv-transpose, whose forward is the input gradient of
//!   the matching convolution and whose backward is that convolution's
//!   forward and weight gradient.

mod backward;
mod forward;
mod im2col;
#[cfg(test)]
mod tests;
mod transpose;

use std::mem::MaybeUninit;

use faer::MatMut;

use crate::dtype::Element;
use crate::tensor::Tensor;

/// Stride, padding and dilation, one entry per spatial axis (2 or 3).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConvParams {
    pub stride: Vec<usize>,
    pub padding: Vec<usize>,
    pub dilation: Vec<usize>,
}

impl ConvParams {
    pub fn new(stride: &[usize], padding: &[usize], dilation: &[usize]) -> ConvParams {
        assert!(
            stride.len() == padding.len() && stride.len() == dilation.len(),
            "conv: stride {stride:?}, padding {padding:?} and dilation {dilation:?} must have one entry per spatial axis"
        );
        assert!(
            stride.iter().chain(dilation).all(|&v| v > 0),
            "conv: stride {stride:?} and dilation {dilation:?} must be positive"
        );
        ConvParams {
            stride: stride.to_vec(),
            padding: padding.to_vec(),
            dilation: dilation.to_vec(),
        }
    }

    pub fn spatial(&self) -> usize {
        self.stride.len()
    }
}

/// The sizes of one convolution, spatial axes lifted to three (depth 1 for a
/// 2-D problem): input `batch × c_in × input`, weight `c_out × c_in × kernel`,
/// output `batch × c_out × output`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Geometry {
    pub batch: usize,
    pub c_in: usize,
    pub c_out: usize,
    pub input: [usize; 3],
    pub kernel: [usize; 3],
    pub output: [usize; 3],
    pub stride: [usize; 3],
    pub padding: [usize; 3],
    pub dilation: [usize; 3],
}

/// `v` (2 or 3 entries) as three, the missing depth filled with `fill`.
fn lift(v: &[usize], fill: usize) -> [usize; 3] {
    match *v {
        [h, w] => [fill, h, w],
        [d, h, w] => [d, h, w],
        _ => unreachable!("spatial rank checked by the caller"),
    }
}

impl Geometry {
    /// The geometry of a convolution of an input of shape `input` by a
    /// weight of shape `weight`; panics (naming `op`) on shapes that do not fit.
    pub fn new(op: &str, input: &[usize], weight: &[usize], p: &ConvParams) -> Geometry {
        let s = p.spatial();
        assert!(
            s == 2 || s == 3,
            "{op}: {s} spatial axes given; 2 or 3 supported"
        );
        assert!(
            input.len() == s + 2 && weight.len() == s + 2,
            "{op}: input {input:?} and weight {weight:?} must both have {} dimensions",
            s + 2
        );
        assert_eq!(
            input[1], weight[1],
            "{op}: input {input:?} has {} channels but weight {weight:?} expects {}",
            input[1], weight[1]
        );
        let (inp, ker) = (lift(&input[2..], 1), lift(&weight[2..], 1));
        let (stride, padding, dilation) = (
            lift(&p.stride, 1),
            lift(&p.padding, 0),
            lift(&p.dilation, 1),
        );
        let mut output = [0; 3];
        for a in 0..3 {
            let span = dilation[a] * (ker[a].max(1) - 1) + 1;
            let padded = inp[a] + 2 * padding[a];
            assert!(
                ker[a] > 0 && padded >= span,
                "{op}: kernel {weight:?} (dilation {:?}) does not fit input {input:?} padded by {:?}",
                p.dilation,
                p.padding
            );
            output[a] = (padded - span) / stride[a] + 1;
        }
        Geometry {
            batch: input[0],
            c_in: input[1],
            c_out: weight[0],
            input: inp,
            kernel: ker,
            output,
            stride,
            padding,
            dilation,
        }
    }

    pub fn in_vol(&self) -> usize {
        self.input.iter().product()
    }

    pub fn out_vol(&self) -> usize {
        self.output.iter().product()
    }

    pub fn k_vol(&self) -> usize {
        self.kernel.iter().product()
    }

    /// Rows of the column matrix: one per (input channel, kernel offset).
    pub fn col_rows(&self) -> usize {
        self.c_in * self.k_vol()
    }

    /// A 1×1 (×1) kernel at stride 1 without padding: the columns are the
    /// input itself, so GEMM reads it directly.
    pub fn pointwise(&self) -> bool {
        self.kernel == [1; 3] && self.stride == [1; 3] && self.padding == [0; 3]
    }

    /// Shape of the output tensor, with `spatial` axes.
    pub fn output_shape(&self, spatial: usize) -> Vec<usize> {
        let mut s = vec![self.batch, self.c_out];
        s.extend_from_slice(&self.output[3 - spatial..]);
        s
    }
}

/// Output positions per tile: a multiple of 96 (a multiple of the GEMM
/// micro-kernel's height for either element type, so no ragged edge) with
/// the tile's `rows` column values near `TILE_BYTES`, which keeps a tile and
/// GEMM's packed panels in a core's L2 between vol2col and GEMM. Measured on
/// the conv3d and conv2d 3×3 benchmarks: 512 KiB with rounding did 20–35%
/// more work per CPU-second than 1 MiB without; 2 MiB and up did far less.
pub(crate) fn tile_len<T>(rows: usize, out_vol: usize) -> usize {
    const TILE_BYTES: usize = 512 << 10;
    const STEP: usize = 96;
    let t = TILE_BYTES / (rows.max(1) * std::mem::size_of::<T>());
    ((t / STEP).max(1) * STEP).min(out_vol).max(1)
}

/// Parallel tasks where the work is cut into a fixed number of pieces: two
/// per thread, so a thread slowed by others on a shared machine can hand
/// work over (four measured no better).
pub(crate) fn tasks() -> usize {
    2 * rayon::current_num_threads()
}

/// Columns `p0..p0 + len` of the `rows × stride` row-major matrix at
/// `base`, row `r` first set to `init(r)`. Setting values just before GEMM
/// overwrites or adds to them costs far less than zeroing a whole output
/// first, and lets outputs be allocated uninitialised.
///
/// # Safety
/// The block must lie in one allocation that the caller may write, and no
/// other reference to it may be live.
pub(crate) unsafe fn init_block<'a, T: Copy>(
    base: *mut T,
    rows: usize,
    stride: usize,
    (p0, len): (usize, usize),
    init: impl Fn(usize) -> T,
) -> MatMut<'a, T> {
    let base = base.add(p0);
    for r in 0..rows {
        let row = std::slice::from_raw_parts_mut(base.add(r * stride) as *mut MaybeUninit<T>, len);
        row.fill(MaybeUninit::new(init(r)));
    }
    MatMut::from_raw_parts_mut(base, rows, len, stride as isize, 1)
}

fn assert_same_dtype(op: &str, a: &Tensor, b: &Tensor) {
    assert_eq!(
        a.dtype(),
        b.dtype(),
        "{op}: element types differ ({} vs {})",
        a.dtype(),
        b.dtype()
    );
    assert_eq!(
        a.device(),
        b.device(),
        "{op}: tensors on different devices ({} vs {})",
        a.device(),
        b.device()
    );
}

/// The GPU buffer of `t`, an operand of an op whose first operand is on
/// the same GPU (checked by `assert_same_dtype`).
#[cfg(feature = "cuda")]
fn gpu(t: &Tensor) -> &crate::cuda::CudaStorage {
    t.cuda_storage()
        .expect("operands checked to share the device")
}

fn check_bias(op: &str, bias: Option<&Tensor>, channels: usize, x: &Tensor) {
    if let Some(b) = bias {
        assert_eq!(
            b.shape(),
            &[channels],
            "{op}: bias of shape {:?} for {channels} output channels",
            b.shape()
        );
        assert_same_dtype(op, x, b);
    }
}

impl Tensor {
    /// Convolution (cross-correlation) of `self` (`N × C_in × spatial…`, 2
    /// or 3 spatial axes) with `weight` (`C_out × C_in × kernel…`), plus an
    /// optional per-channel `bias`.
    pub fn conv(&self, weight: &Tensor, bias: Option<&Tensor>, params: &ConvParams) -> Tensor {
        let op = conv_name(params);
        let g = Geometry::new(op, self.shape(), weight.shape(), params);
        assert_same_dtype(op, self, weight);
        check_bias(op, bias, g.c_out, self);
        #[cfg(feature = "cuda")]
        if let Some(x) = self.cuda_storage() {
            let y = crate::cuda::conv::forward(x, gpu(weight), bias.map(gpu), &g, params.spatial());
            return Tensor::from_cuda(y, g.output_shape(params.spatial()));
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => T::into_storage(forward::conv_forward(
            &g,
            self.as_slice::<T>(),
            weight.as_slice::<T>(),
            bias.map(|b| b.as_slice::<T>()),
        )));
        Tensor::from_cpu(data, g.output_shape(params.spatial()))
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
        assert_same_dtype(op, self, weight);
        #[cfg(feature = "cuda")]
        if let Some(gy) = self.cuda_storage() {
            let dx = crate::cuda::conv::input_grad(gy, gpu(weight), &g, params.spatial());
            return Tensor::from_cuda(dx, input_shape.to_vec());
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => T::into_storage(backward::conv_input_grad(
            &g,
            self.as_slice::<T>(),
            weight.as_slice::<T>(),
        )));
        Tensor::from_cpu(data, input_shape.to_vec())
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
        assert_same_dtype(op, self, grad_out);
        #[cfg(feature = "cuda")]
        if let Some(x) = self.cuda_storage() {
            let dw = crate::cuda::conv::weight_grad(x, gpu(grad_out), &g, params.spatial());
            return Tensor::from_cuda(dw, weight_shape.to_vec());
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => T::into_storage(backward::conv_weight_grad(
            &g,
            self.as_slice::<T>(),
            grad_out.as_slice::<T>(),
        )));
        Tensor::from_cpu(data, weight_shape.to_vec())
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
        #[cfg(feature = "cuda")]
        if let Some(gy) = self.cuda_storage() {
            return Tensor::from_cuda(crate::cuda::conv::bias_grad(gy, n, c, vol), vec![c]);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => T::into_storage(
            backward::channel_sums(self.as_slice::<T>(), n, c, vol)));
        Tensor::from_cpu(data, vec![c])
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

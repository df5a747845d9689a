//! The descriptors of ops that both backends read: element-wise, reduction
//! and padding kinds, convolution geometry, the Adam step's constants.
//! Neither backend owns them (the CPU kernels in `ops/*/cpu.rs` and the
//! CUDA ones in `ops/*/cuda.rs` both import from here), so no kernel file
//! imports another backend's.

use crate::tensor::Tensor;

#[derive(Copy, Clone, Debug, PartialEq)]
pub enum UnaryOp {
    Neg,
    Exp,
    Log,
    Abs,
    Sqrt,
    Recip,
    Square,
    /// Sign: -1, 0 or 1.
    Sign,
    Powf(f64),
    Clamp(f64, f64),
    /// `x * scale + shift`.
    Affine(f64, f64),
    LeakyRelu(f64),
    /// Derivative of leaky ReLU: 1 where x > 0, else the slope.
    LeakyReluGrad(f64),
    /// 1 where `lo <= x <= hi`, else 0 (the derivative mask of clamp).
    InRange(f64, f64),
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    Add,
    Sub,
    Mul,
    Div,
    Maximum,
    Minimum,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    Sum,
    Mean,
    Max,
    Min,
}

/// How `pad` fills the new border.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum PadMode {
    Zeros,
    /// Repeat the edge value (PyTorch's `replicate`).
    Replicate,
}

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

/// The step's constants, computed in double precision as PyTorch does;
/// kernels round them to the element type.
pub(crate) struct AdamScalars {
    pub one_m_b1: f64,
    pub b2: f64,
    pub one_m_b2: f64,
    pub neg_step_size: f64,
    pub bias2_sqrt: f64,
    pub eps: f64,
}

impl AdamScalars {
    pub(crate) fn new(t: u64, lr: f64, beta1: f64, beta2: f64, eps: f64) -> AdamScalars {
        let bias1 = 1.0 - beta1.powi(t as i32);
        AdamScalars {
            one_m_b1: 1.0 - beta1,
            b2: beta2,
            one_m_b2: 1.0 - beta2,
            neg_step_size: -lr / bias1,
            bias2_sqrt: (1.0 - beta2.powi(t as i32)).sqrt(),
            eps,
        }
    }
}

/// The window sweep along one axis.
#[derive(Copy, Clone, Debug)]
pub(crate) struct PoolAxis {
    pub input: usize,
    pub kernel: usize,
    pub stride: usize,
    pub pad: usize,
    pub output: usize,
}

impl PoolAxis {
    /// PyTorch's `pooling_output_shape`: in ceil mode the last window may
    /// overhang the padded input (the first one too, for a kernel larger
    /// than it), but one that would start inside the right padding is
    /// dropped.
    pub(crate) fn new(
        op: &str,
        input: usize,
        kernel: usize,
        stride: usize,
        pad: usize,
        ceil: bool,
    ) -> PoolAxis {
        assert!(
            kernel > 0 && stride > 0 && input > 0,
            "{op}: kernel {kernel}, stride {stride} and input size {input} must be positive"
        );
        assert!(
            pad <= kernel / 2,
            "{op}: padding {pad} is more than half the kernel {kernel}"
        );
        // Signed: in ceil mode a kernel may exceed the padded input.
        let span = (input + 2 * pad) as isize - kernel as isize;
        let s = stride as isize;
        let mut output = if ceil {
            (span + s - 1).div_euclid(s) + 1
        } else {
            span.div_euclid(s) + 1
        };
        if ceil && (output - 1) * s >= (input + pad) as isize {
            output -= 1;
        }
        assert!(
            output >= 1,
            "{op}: kernel {kernel} (stride {stride}, padding {pad}) leaves no output for input size {input}"
        );
        let output = output as usize;
        PoolAxis {
            input,
            kernel,
            stride,
            pad,
            output,
        }
    }

    /// Window `o` in padded coordinates `[start, end)`, end clipped to the
    /// padded input (the ceil-mode overhang is not part of the window).
    pub(crate) fn padded(&self, o: usize) -> (isize, isize) {
        let start = (o * self.stride) as isize - self.pad as isize;
        let end = (start + self.kernel as isize).min((self.input + self.pad) as isize);
        (start, end)
    }

    /// The outputs whose window column `k` falls inside the input, and the
    /// input index the first of them reads (output `o` reads
    /// `o·stride + k − pad`; meaningless for an empty range).
    pub(crate) fn reading(&self, k: usize) -> (std::ops::Range<usize>, usize) {
        let (s, p) = (self.stride, self.pad);
        let lo = p.saturating_sub(k).div_ceil(s).min(self.output);
        let hi = (self.input + p)
            .saturating_sub(k)
            .div_ceil(s)
            .clamp(lo, self.output);
        (lo..hi, (lo * s + k).saturating_sub(p))
    }

    /// Window `o` clipped to the input: `[start, end)`.
    pub(crate) fn clipped(&self, o: usize) -> (usize, usize) {
        let (s, e) = self.padded(o);
        (s.max(0) as usize, e.min(self.input as isize) as usize)
    }
}

/// Geometry of one 2-D pooling call.
pub(crate) struct Pool2d {
    pub n: usize,
    pub c: usize,
    pub h: PoolAxis,
    pub w: PoolAxis,
}

impl Pool2d {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        op: &str,
        shape: &[usize],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        ceil: bool,
    ) -> Pool2d {
        assert!(
            shape.len() == 4,
            "{op}: input of shape {shape:?} is not N×C×H×W"
        );
        Pool2d {
            n: shape[0],
            c: shape[1],
            h: PoolAxis::new(op, shape[2], kernel[0], stride[0], padding[0], ceil),
            w: PoolAxis::new(op, shape[3], kernel[1], stride[1], padding[1], ceil),
        }
    }

    pub(crate) fn in_plane(&self) -> usize {
        self.h.input * self.w.input
    }

    pub(crate) fn out_plane(&self) -> usize {
        self.h.output * self.w.output
    }

    pub(crate) fn out_shape(&self) -> [usize; 4] {
        [self.n, self.c, self.h.output, self.w.output]
    }

    pub(crate) fn in_shape(&self) -> [usize; 4] {
        [self.n, self.c, self.h.input, self.w.input]
    }

    pub(crate) fn check_grad(&self, op: &str, g: &Tensor) {
        assert!(
            g.shape() == self.out_shape(),
            "{op}: gradient of shape {:?}, expected {:?}",
            g.shape(),
            self.out_shape()
        );
    }
}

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

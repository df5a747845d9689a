//! 2-D max and average pooling over `N×C×H×W` inputs, forward and
//! backward, with PyTorch's window geometry. Parallel over the `N·C` planes.

use num_traits::Zero;

use crate::dtype::Element;
use crate::ops::par::{build_chunks, for_each_chunk2};
use crate::tensor::Tensor;

/// The window sweep along one axis.
#[derive(Copy, Clone, Debug)]
struct Axis {
    input: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
    output: usize,
}

impl Axis {
    /// PyTorch's `pooling_output_shape`: in ceil mode the last window may
    /// overhang the padded input (the first one too, for a kernel larger
    /// than it), but one that would start inside the right padding is
    /// dropped.
    fn new(op: &str, input: usize, kernel: usize, stride: usize, pad: usize, ceil: bool) -> Axis {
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
        Axis {
            input,
            kernel,
            stride,
            pad,
            output,
        }
    }

    /// Window `o` in padded coordinates `[start, end)`, end clipped to the
    /// padded input (the ceil-mode overhang is not part of the window).
    fn padded(&self, o: usize) -> (isize, isize) {
        let start = (o * self.stride) as isize - self.pad as isize;
        let end = (start + self.kernel as isize).min((self.input + self.pad) as isize);
        (start, end)
    }

    /// The outputs whose window column `k` falls inside the input, and the
    /// input index the first of them reads (output `o` reads
    /// `o·stride + k − pad`; meaningless for an empty range).
    fn reading(&self, k: usize) -> (std::ops::Range<usize>, usize) {
        let (s, p) = (self.stride, self.pad);
        let lo = p.saturating_sub(k).div_ceil(s).min(self.output);
        let hi = (self.input + p)
            .saturating_sub(k)
            .div_ceil(s)
            .clamp(lo, self.output);
        (lo..hi, (lo * s + k).saturating_sub(p))
    }

    /// Window `o` clipped to the input: `[start, end)`.
    fn clipped(&self, o: usize) -> (usize, usize) {
        let (s, e) = self.padded(o);
        (s.max(0) as usize, e.min(self.input as isize) as usize)
    }
}

/// Geometry of one pooling call.
struct Pool2d {
    n: usize,
    c: usize,
    h: Axis,
    w: Axis,
}

impl Pool2d {
    #[allow(clippy::too_many_arguments)]
    fn new(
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
            h: Axis::new(op, shape[2], kernel[0], stride[0], padding[0], ceil),
            w: Axis::new(op, shape[3], kernel[1], stride[1], padding[1], ceil),
        }
    }

    fn in_plane(&self) -> usize {
        self.h.input * self.w.input
    }

    fn out_plane(&self) -> usize {
        self.h.output * self.w.output
    }

    fn out_shape(&self) -> [usize; 4] {
        [self.n, self.c, self.h.output, self.w.output]
    }

    fn in_shape(&self) -> [usize; 4] {
        [self.n, self.c, self.h.input, self.w.input]
    }

    /// The geometry as the GPU kernels take it.
    #[cfg(feature = "cuda")]
    fn geom(&self) -> crate::cuda::pool::PoolGeom {
        let i = |v: usize| v as i64;
        crate::cuda::pool::PoolGeom {
            planes: i(self.n * self.c),
            ih: i(self.h.input),
            iw: i(self.w.input),
            oh: i(self.h.output),
            ow: i(self.w.output),
            kh: i(self.h.kernel),
            kw: i(self.w.kernel),
            sh: i(self.h.stride),
            sw: i(self.w.stride),
            ph: i(self.h.pad),
            pw: i(self.w.pad),
        }
    }

    fn check_grad(&self, op: &str, g: &Tensor) {
        assert!(
            g.shape() == self.out_shape(),
            "{op}: gradient of shape {:?}, expected {:?}",
            g.shape(),
            self.out_shape()
        );
    }
}

// The plane kernels work one output row at a time: for every input row and
// kernel column they update all outputs of the row, visiting each output's
// window in PyTorch's row-major order, so each output's chain of updates
// runs independently of its neighbours' and the loops pipeline.

/// Window `(oh, ow)` scanned as PyTorch does: row-major, the first maximum
/// wins, a NaN wins and propagates, the index starting at the window's
/// first element.
fn max_window<T: Element>(p: &Pool2d, x: &[T], oh: usize, ow: usize) -> (T, u32) {
    let wi = p.w.input;
    let ((hs, he), (ws, we)) = (p.h.clipped(oh), p.w.clipped(ow));
    let (mut best, mut at) = (T::neg_infinity(), hs * wi + ws);
    for ih in hs..he {
        for iw in ws..we {
            let v = x[ih * wi + iw];
            if v > best || v.is_nan() {
                best = v;
                at = ih * wi + iw;
            }
        }
    }
    (best, at as u32)
}

/// Two sweeps per output row with no data-dependent branch (random data
/// would mispredict most of them): the maxima, then the index of each
/// maximum's first occurrence (the window visited in reverse order, the
/// last match kept). A row holding a NaN is redone by `max_window`.
fn max_plane<T: Element>(p: &Pool2d, x: &[T], y: &mut [T], idx: &mut [u32]) {
    let (wi, wo, s) = (p.w.input, p.w.output, p.w.stride);
    for oh in 0..p.h.output {
        let (hs, he) = p.h.clipped(oh);
        let yr = &mut y[oh * wo..(oh + 1) * wo];
        let ir = &mut idx[oh * wo..(oh + 1) * wo];
        yr.fill(T::neg_infinity());
        let mut nan = false;
        for ih in hs..he {
            let row = &x[ih * wi..(ih + 1) * wi];
            for kw in 0..p.w.kernel {
                let (outs, first) = p.w.reading(kw);
                if outs.is_empty() {
                    continue;
                }
                for (j, b) in yr[outs].iter_mut().enumerate() {
                    let v = row[first + j * s];
                    *b = if v > *b { v } else { *b };
                    nan |= v.is_nan();
                }
            }
        }
        if nan {
            for ow in 0..wo {
                (yr[ow], ir[ow]) = max_window(p, x, oh, ow);
            }
            continue;
        }
        for (ow, at) in ir.iter_mut().enumerate() {
            *at = (hs * wi + p.w.clipped(ow).0) as u32;
        }
        for ih in (hs..he).rev() {
            let row = &x[ih * wi..(ih + 1) * wi];
            for kw in (0..p.w.kernel).rev() {
                let (outs, first) = p.w.reading(kw);
                if outs.is_empty() {
                    continue;
                }
                let (yr, ir) = (&yr[outs.clone()], &mut ir[outs]);
                for (j, (at, &b)) in ir.iter_mut().zip(yr).enumerate() {
                    let pos = (ih * wi + first + j * s) as u32;
                    let hit = ((row[first + j * s] == b) as u32).wrapping_neg();
                    *at = (*at & !hit) | (pos & hit);
                }
            }
        }
    }
}

/// Average pooling divides window `(oh, ow)` by its row count times its
/// column count: padded zeros count (count_include_pad), the ceil-mode
/// overhang does not. The column counts, computed once per call.
fn column_counts<T: Element>(p: &Pool2d) -> Vec<T> {
    (0..p.w.output)
        .map(|ow| {
            let (ws, we) = p.w.padded(ow);
            T::from_f64_lossy((we - ws) as f64)
        })
        .collect()
}

/// The row count of output row `oh`'s windows (see `column_counts`).
fn row_count<T: Element>(p: &Pool2d, oh: usize) -> T {
    let (hs, he) = p.h.padded(oh);
    T::from_f64_lossy((he - hs) as f64)
}

/// `out[j] += row[first + j·stride]` over `out`: plain slices at stride 1,
/// so the loop vectorises.
#[inline(always)]
fn add_strided<T: Element>(out: &mut [T], row: &[T], first: usize, stride: usize) {
    if stride == 1 {
        let n = out.len();
        for (o, &v) in out.iter_mut().zip(&row[first..first + n]) {
            *o += v;
        }
    } else {
        for (o, &v) in out.iter_mut().zip(row[first..].iter().step_by(stride)) {
            *o += v;
        }
    }
}

fn avg_plane<T: Element>(p: &Pool2d, columns: &[T], x: &[T], y: &mut [T]) {
    let (wi, wo, s) = (p.w.input, p.w.output, p.w.stride);
    for oh in 0..p.h.output {
        let (hs, he) = p.h.clipped(oh);
        let yr = &mut y[oh * wo..(oh + 1) * wo];
        for ih in hs..he {
            let row = &x[ih * wi..(ih + 1) * wi];
            for kw in 0..p.w.kernel {
                let (outs, first) = p.w.reading(kw);
                if !outs.is_empty() {
                    add_strided(&mut yr[outs], row, first, s);
                }
            }
        }
        let rows = row_count::<T>(p, oh);
        for (o, &c) in yr.iter_mut().zip(columns) {
            *o /= rows * c;
        }
    }
}

fn avg_plane_backward<T: Element>(p: &Pool2d, columns: &[T], g: &[T], gx: &mut [T]) {
    let (wi, wo, s) = (p.w.input, p.w.output, p.w.stride);
    let mut share = vec![T::zero(); wo];
    for oh in 0..p.h.output {
        let (hs, he) = p.h.clipped(oh);
        let rows = row_count::<T>(p, oh);
        for ((v, &g), &c) in share
            .iter_mut()
            .zip(&g[oh * wo..(oh + 1) * wo])
            .zip(columns)
        {
            *v = g / (rows * c);
        }
        for ih in hs..he {
            let row = &mut gx[ih * wi..(ih + 1) * wi];
            for kw in 0..p.w.kernel {
                let (outs, first) = p.w.reading(kw);
                if outs.is_empty() {
                    continue;
                }
                let share = &share[outs];
                if s == 1 {
                    for (o, &v) in row[first..first + share.len()].iter_mut().zip(share) {
                        *o += v;
                    }
                } else {
                    for (o, &v) in row[first..].iter_mut().step_by(s).zip(share) {
                        *o += v;
                    }
                }
            }
        }
    }
}

/// Where each output of `max_pool2d` found its maximum: the index within
/// its input plane, kept on the device of the input for the backward pass.
pub struct MaxPoolIndices(Indices);

enum Indices {
    Host(Vec<u32>),
    #[cfg(feature = "cuda")]
    Cuda(crate::cuda::pool::DeviceIndices),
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

/// Each output's gradient `g` added to its maximum.
fn max_backward_cpu(p: &Pool2d, g: &Tensor, indices: &[u32]) -> Tensor {
    let (ip, op) = (p.in_plane(), p.out_plane());
    crate::dispatch_dtype!(g.dtype(), T => {
        let g = g.as_slice::<T>();
        let gx = build_chunks(p.n * p.c * ip, ip, ip + g.len(), |i, out: &mut [T]| {
            for (&gv, &at) in g[i * op..(i + 1) * op].iter().zip(&indices[i * op..(i + 1) * op]) {
                out[at as usize] += gv;
            }
        });
        Tensor::from_vec(gx, &p.in_shape())
    })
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
        #[cfg(feature = "cuda")]
        if let Some(x) = self.cuda_storage() {
            let (y, idx) = crate::cuda::pool::max_pool2d(x, &p.geom());
            let y = Tensor::from_cuda(y, p.out_shape().to_vec());
            return (y, MaxPoolIndices(Indices::Cuda(idx)));
        }
        let (ip, op) = (p.in_plane(), p.out_plane());
        let mut idx = vec![0u32; p.n * p.c * op];
        let y = crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let mut y = vec![T::zero(); p.n * p.c * op];
            let work = x.len() * kernel[0] * kernel[1] / (stride[0] * stride[1]).max(1);
            for_each_chunk2(&mut y, &mut idx, op, op, work, |i, yp, at| {
                max_plane(&p, &x[i * ip..(i + 1) * ip], yp, at)
            });
            Tensor::from_vec(y, &p.out_shape())
        });
        (y, MaxPoolIndices(Indices::Host(idx)))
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
        match &indices.0 {
            Indices::Host(v) => max_backward_cpu(&p, self, v),
            #[cfg(feature = "cuda")]
            Indices::Cuda(idx) => {
                let g = self.cuda_storage().expect("checked: same device");
                let gx = crate::cuda::pool::max_pool2d_backward(g, idx, &p.geom());
                Tensor::from_cuda(gx, p.in_shape().to_vec())
            }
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
        #[cfg(feature = "cuda")]
        if let Some(x) = self.cuda_storage() {
            let y = crate::cuda::pool::avg_pool2d(x, &p.geom());
            return Tensor::from_cuda(y, p.out_shape().to_vec());
        }
        let (ip, op) = (p.in_plane(), p.out_plane());
        crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let work = x.len() * kernel[0] * kernel[1] / (stride[0] * stride[1]).max(1);
            let columns = column_counts::<T>(&p);
            let y = build_chunks(p.n * p.c * op, op, work, |i, out: &mut [T]| {
                avg_plane(&p, &columns, &x[i * ip..(i + 1) * ip], out)
            });
            Tensor::from_vec(y, &p.out_shape())
        })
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
        #[cfg(feature = "cuda")]
        if let Some(g) = self.cuda_storage() {
            let gx = crate::cuda::pool::avg_pool2d_backward(g, &p.geom());
            return Tensor::from_cuda(gx, p.in_shape().to_vec());
        }
        let (ip, op) = (p.in_plane(), p.out_plane());
        crate::dispatch_dtype!(self.dtype(), T => {
            let g = self.as_slice::<T>();
            let len = p.n * p.c * ip;
            let work = len * kernel[0] * kernel[1] / (stride[0] * stride[1]).max(1);
            let columns = column_counts::<T>(&p);
            let gx = build_chunks(len, ip, work, |i, out: &mut [T]| {
                avg_plane_backward(&p, &columns, &g[i * op..(i + 1) * op], out)
            });
            Tensor::from_vec(gx, &p.in_shape())
        })
    }
}

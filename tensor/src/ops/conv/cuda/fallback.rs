//! Convolutions without cuDNN: column matrices built by the `vol2col`
//! kernel multiplied by cuBLAS, as the CPU kernels do with faer.
//!
//! cuBLAS is column-major: a row-major `r × c` matrix is the column-major
//! `c × r` matrix (its transpose) with leading dimension `c`, so each
//! product below is written for the transposes (`Yᵀ = colsᵀ · Wᵀ`, …).
//! Column matrices are built for bounded groups of images and output
//! positions (`COLS_BYTES`); the input gradient's column gradient is
//! gathered back (`col2vol`) one input element per thread, so no sum needs
//! atomics and every result is the same from run to run.

use std::ffi::{c_int, c_longlong, c_void};

use cudarc::cublas::sys;

use super::SOURCE;
use crate::cuda::{grid_1d, CudaDevice, CudaStorage, Launch};
use crate::descriptors::Geometry;
use crate::dtype::DType;

/// Scratch for one group of column values: large enough that a group is
/// a big GEMM, small beside the tensors of a training step.
const COLS_BYTES: usize = 256 << 20;

/// Mirror of the kernels' `ConvGeom`.
#[repr(C)]
#[derive(Copy, Clone)]
struct ConvGeom {
    c_in: i64,
    input: [i64; 3],
    kernel: [i64; 3],
    output: [i64; 3],
    stride: [i64; 3],
    padding: [i64; 3],
    dilation: [i64; 3],
}

impl ConvGeom {
    fn new(g: &Geometry) -> ConvGeom {
        let a = |v: [usize; 3]| v.map(|x| x as i64);
        ConvGeom {
            c_in: g.c_in as i64,
            input: a(g.input),
            kernel: a(g.kernel),
            output: a(g.output),
            stride: a(g.stride),
            padding: a(g.padding),
            dilation: a(g.dilation),
        }
    }
}

/// A size as cuBLAS's 32-bit integer.
fn int(v: usize) -> c_int {
    c_int::try_from(v).unwrap_or_else(|_| {
        panic!("conv (CUDA, im2col path): size {v} exceeds cuBLAS's 32-bit limit")
    })
}

/// One column-major strided-batched product `C = op(A) · op(B)` (`+ C`
/// with `accumulate`); pointers are device addresses, offsets and strides
/// in elements.
struct Gemm {
    ta: bool,
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    a: u64,
    lda: usize,
    stride_a: usize,
    b: u64,
    ldb: usize,
    stride_b: usize,
    c: u64,
    ldc: usize,
    stride_c: usize,
    batch: usize,
    accumulate: bool,
}

impl Gemm {
    fn run(&self, dev: &CudaDevice, dtype: DType) {
        let op = |t: bool| {
            if t {
                sys::cublasOperation_t::CUBLAS_OP_T
            } else {
                sys::cublasOperation_t::CUBLAS_OP_N
            }
        };
        let (data, compute) = match dtype {
            DType::F32 if crate::cuda::settings::allow_tf32() => (
                sys::cudaDataType::CUDA_R_32F,
                sys::cublasComputeType_t::CUBLAS_COMPUTE_32F_FAST_TF32,
            ),
            DType::F32 => (
                sys::cudaDataType::CUDA_R_32F,
                sys::cublasComputeType_t::CUBLAS_COMPUTE_32F,
            ),
            DType::F64 => (
                sys::cudaDataType::CUDA_R_64F,
                sys::cublasComputeType_t::CUBLAS_COMPUTE_64F,
            ),
        };
        let beta = if self.accumulate { 1.0 } else { 0.0 };
        let (alpha32, beta32, alpha64, beta64) = (1f32, beta as f32, 1f64, beta);
        let (alpha, beta): (*const c_void, *const c_void) = match dtype {
            DType::F32 => (
                &alpha32 as *const f32 as *const c_void,
                &beta32 as *const f32 as *const c_void,
            ),
            DType::F64 => (
                &alpha64 as *const f64 as *const c_void,
                &beta64 as *const f64 as *const c_void,
            ),
        };
        let stride = |s: usize| s as c_longlong;
        dev.context().bind_to_thread().expect("bind context");
        // SAFETY: the caller sized every operand for these dimensions,
        // leading dimensions and strides; the scalars outlive the call
        // (host pointer mode reads them before it returns).
        unsafe {
            sys::cublasGemmStridedBatchedEx(
                *dev.blas().handle(),
                op(self.ta),
                op(self.tb),
                int(self.m),
                int(self.n),
                int(self.k),
                alpha,
                self.a as *const c_void,
                data,
                int(self.lda),
                stride(self.stride_a),
                self.b as *const c_void,
                data,
                int(self.ldb),
                stride(self.stride_b),
                beta,
                self.c as *mut c_void,
                data,
                int(self.ldc),
                stride(self.stride_c),
                int(self.batch),
                compute,
                sys::cublasGemmAlgo_t::CUBLAS_GEMM_DEFAULT,
            )
            .result()
        }
        .unwrap_or_else(|e| panic!("cuda:{}: conv GEMM (cuBLAS): {e:?}", dev.ordinal()));
    }
}

/// `base` advanced by `elems` elements of `dtype`.
fn at(base: u64, elems: usize, dtype: DType) -> u64 {
    base + (elems * dtype.size_in_bytes()) as u64
}

/// Columns of images `n0..n0 + nb` at output positions `p0..p0 + len`
/// into `cols` (`nb × rows × len`).
fn vol2col(
    x: &CudaStorage,
    cols: &CudaStorage,
    g: &Geometry,
    (n0, nb): (usize, usize),
    (p0, len): (usize, usize),
) {
    let total = nb * g.col_rows() * len;
    Launch::new(x.device(), &SOURCE, x.dtype(), "vol2col")
        .buf(x)
        .buf(cols)
        .pod(&ConvGeom::new(g))
        .int(n0 as i64)
        .int(nb as i64)
        .int(p0 as i64)
        .int(len as i64)
        .run(grid_1d(total));
}

/// How to cut `units` units of `unit_bytes` each (images, channels or
/// positions) so that a group's scratch stays near `COLS_BYTES`: units per
/// group, at least one.
fn per_group(unit_bytes: usize, units: usize) -> usize {
    (COLS_BYTES / unit_bytes.max(1)).clamp(1, units.max(1))
}

/// `y = conv(x, w)` (`y` allocated, every value written).
pub(super) fn forward(x: &CudaStorage, w: &CudaStorage, y: &CudaStorage, g: &Geometry) {
    let (dev, dt) = (x.device(), x.dtype());
    let (rows, out_vol, in_vol) = (g.col_rows(), g.out_vol(), g.in_vol());
    if g.pointwise() {
        // Yₙᵀ (vol × c_out) = Xₙᵀ (vol × c_in) · Wᵀ (c_in × c_out).
        Gemm {
            ta: false,
            tb: false,
            m: out_vol,
            n: g.c_out,
            k: g.c_in,
            a: x.device_ptr(),
            lda: in_vol,
            stride_a: g.c_in * in_vol,
            b: w.device_ptr(),
            ldb: g.c_in,
            stride_b: 0,
            c: y.device_ptr(),
            ldc: out_vol,
            stride_c: g.c_out * out_vol,
            batch: g.batch,
            accumulate: false,
        }
        .run(dev, dt);
        return;
    }
    let size = dt.size_in_bytes();
    let (nb, len) = if rows * out_vol * size <= COLS_BYTES {
        (per_group(rows * out_vol * size, g.batch), out_vol)
    } else {
        (1, per_group(rows * size, out_vol))
    };
    let cols = CudaStorage::alloc(dev, dt, nb * rows * len);
    for n0 in (0..g.batch).step_by(nb) {
        let nb = nb.min(g.batch - n0);
        for p0 in (0..out_vol).step_by(len) {
            let len = len.min(out_vol - p0);
            vol2col(x, &cols, g, (n0, nb), (p0, len));
            // Y tileᵀ (len × c_out) = colsᵀ (len × rows) · Wᵀ (rows × c_out).
            Gemm {
                ta: false,
                tb: false,
                m: len,
                n: g.c_out,
                k: rows,
                a: cols.device_ptr(),
                lda: len,
                stride_a: rows * len,
                b: w.device_ptr(),
                ldb: rows,
                stride_b: 0,
                c: at(y.device_ptr(), n0 * g.c_out * out_vol + p0, dt),
                ldc: out_vol,
                stride_c: g.c_out * out_vol,
                batch: nb,
                accumulate: false,
            }
            .run(dev, dt);
        }
    }
}

/// `dx`, the input gradient given the output gradient `gy`.
pub(super) fn input_grad(gy: &CudaStorage, w: &CudaStorage, dx: &CudaStorage, g: &Geometry) {
    let (dev, dt) = (gy.device(), gy.dtype());
    let (rows, out_vol, k_vol) = (g.col_rows(), g.out_vol(), g.k_vol());
    if g.pointwise() {
        // dXₙᵀ (vol × c_in) = gYₙᵀ (vol × c_out) · W (c_out × c_in).
        Gemm {
            ta: false,
            tb: true,
            m: out_vol,
            n: g.c_in,
            k: g.c_out,
            a: gy.device_ptr(),
            lda: out_vol,
            stride_a: g.c_out * out_vol,
            b: w.device_ptr(),
            ldb: g.c_in,
            stride_b: 0,
            c: dx.device_ptr(),
            ldc: out_vol,
            stride_c: g.c_in * out_vol,
            batch: g.batch,
            accumulate: false,
        }
        .run(dev, dt);
        return;
    }
    // Groups of images (all channels) when an image's column gradient
    // fits the scratch, else groups of channels of one image.
    let channel_bytes = k_vol * out_vol * dt.size_in_bytes();
    let (nb, ct) = if g.c_in * channel_bytes <= COLS_BYTES {
        (per_group(g.c_in * channel_bytes, g.batch), g.c_in)
    } else {
        (1, per_group(channel_bytes, g.c_in))
    };
    let dcols = CudaStorage::alloc(dev, dt, nb * ct * k_vol * out_vol);
    for n0 in (0..g.batch).step_by(nb) {
        let nb = nb.min(g.batch - n0);
        for c0 in (0..g.c_in).step_by(ct) {
            let ct = ct.min(g.c_in - c0);
            // dcolsᵀ (out_vol × ct·k) = gYₙᵀ (out_vol × c_out) · W[:, c0·k ..] (c_out × ct·k).
            Gemm {
                ta: false,
                tb: true,
                m: out_vol,
                n: ct * k_vol,
                k: g.c_out,
                a: at(gy.device_ptr(), n0 * g.c_out * out_vol, dt),
                lda: out_vol,
                stride_a: g.c_out * out_vol,
                b: at(w.device_ptr(), c0 * k_vol, dt),
                ldb: rows,
                stride_b: 0,
                c: dcols.device_ptr(),
                ldc: out_vol,
                stride_c: ct * k_vol * out_vol,
                batch: nb,
                accumulate: false,
            }
            .run(dev, dt);
            Launch::new(dev, &SOURCE, dt, "col2vol")
                .buf(&dcols)
                .buf(dx)
                .pod(&ConvGeom::new(g))
                .int(n0 as i64)
                .int(nb as i64)
                .int(c0 as i64)
                .int(ct as i64)
                .run(grid_1d(nb * ct * g.in_vol()));
        }
    }
}

/// `dw`, the weight gradient of a convolution of `x` given the output
/// gradient `gy`: the images' products summed in order.
pub(super) fn weight_grad(x: &CudaStorage, gy: &CudaStorage, dw: &CudaStorage, g: &Geometry) {
    let (dev, dt) = (x.device(), x.dtype());
    let (rows, out_vol, in_vol) = (g.col_rows(), g.out_vol(), g.in_vol());
    if g.pointwise() {
        for n in 0..g.batch {
            // dWᵀ (c_in × c_out) += Xₙ (c_in × vol) · gYₙᵀ (vol × c_out).
            Gemm {
                ta: true,
                tb: false,
                m: g.c_in,
                n: g.c_out,
                k: out_vol,
                a: at(x.device_ptr(), n * g.c_in * in_vol, dt),
                lda: in_vol,
                stride_a: 0,
                b: at(gy.device_ptr(), n * g.c_out * out_vol, dt),
                ldb: out_vol,
                stride_b: 0,
                c: dw.device_ptr(),
                ldc: g.c_in,
                stride_c: 0,
                batch: 1,
                accumulate: n > 0,
            }
            .run(dev, dt);
        }
        return;
    }
    let size = dt.size_in_bytes();
    let (nb, len) = if rows * out_vol * size <= COLS_BYTES {
        (per_group(rows * out_vol * size, g.batch), out_vol)
    } else {
        (1, per_group(rows * size, out_vol))
    };
    let cols = CudaStorage::alloc(dev, dt, nb * rows * len);
    let mut first = true;
    for n0 in (0..g.batch).step_by(nb) {
        let nb = nb.min(g.batch - n0);
        for p0 in (0..out_vol).step_by(len) {
            let len = len.min(out_vol - p0);
            vol2col(x, &cols, g, (n0, nb), (p0, len));
            for b in 0..nb {
                // dWᵀ (rows × c_out) += cols (rows × len) · gY tileᵀ (len × c_out).
                Gemm {
                    ta: true,
                    tb: false,
                    m: rows,
                    n: g.c_out,
                    k: len,
                    a: at(cols.device_ptr(), b * rows * len, dt),
                    lda: len,
                    stride_a: 0,
                    b: at(gy.device_ptr(), (n0 + b) * g.c_out * out_vol + p0, dt),
                    ldb: out_vol,
                    stride_b: 0,
                    c: dw.device_ptr(),
                    ldc: rows,
                    stride_c: 0,
                    batch: 1,
                    accumulate: !first,
                }
                .run(dev, dt);
                first = false;
            }
        }
    }
}

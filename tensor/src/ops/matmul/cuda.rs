//! Matrix products on the GPU through cuBLAS, in strict FP32/FP64: the
//! handle's math mode is set to CUBLAS_DEFAULT_MATH (no TF32 tensor-core
//! rounding) before each product, whatever else may have changed it.
//!
//! cuBLAS is column-major; a row-major matrix is its transpose seen
//! column-major, so the row-major C = A'·B' is computed as Cᵀ = B'ᵀ·A'ᵀ.

use cudarc::cublas::{result, sys};

use crate::cuda::CudaStorage;
use crate::dtype::DType;

/// One batched product: `batch` times C (m×n) = A' (m×k) · B' (k×n), A'
/// being A or, when `ta`, the transpose of A stored k×m (likewise B').
/// An operand that is not `*_batched` is the same matrix for every batch.
#[derive(Copy, Clone, Debug)]
pub(crate) struct Gemm {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub ta: bool,
    pub tb: bool,
    pub batch: usize,
    pub a_batched: bool,
    pub b_batched: bool,
}

fn int(v: usize, what: &str) -> i32 {
    i32::try_from(v)
        .unwrap_or_else(|_| panic!("matmul: {what} = {v} exceeds cuBLAS's 32-bit sizes"))
}

pub(crate) fn matmul(a: &CudaStorage, b: &CudaStorage, g: Gemm) -> CudaStorage {
    let dev = a.device();
    let dtype = a.dtype();
    let n_out = g.batch * g.m * g.n;
    if n_out == 0 || g.k == 0 {
        return CudaStorage::zeros(dev, dtype, n_out);
    }
    let c = CudaStorage::alloc(dev, dtype, n_out);
    let op = |t: bool| {
        if t {
            sys::cublasOperation_t::CUBLAS_OP_T
        } else {
            sys::cublasOperation_t::CUBLAS_OP_N
        }
    };
    let (m, n, k) = (int(g.n, "n"), int(g.m, "m"), int(g.k, "k"));
    let lda = if g.tb { k } else { m };
    let ldb = if g.ta { n } else { k };
    let stride_a = if g.b_batched { (g.k * g.n) as i64 } else { 0 };
    let stride_b = if g.a_batched { (g.m * g.k) as i64 } else { 0 };
    let stride_c = (g.m * g.n) as i64;
    let batch = int(g.batch, "batch");
    let (pa, pb, pc) = (b.device_ptr(), a.device_ptr(), c.device_ptr());
    let blas = dev.blas();
    dev.context().bind_to_thread().expect("bind context");
    // SAFETY: the pointers address buffers of at least the sizes the
    // leading dimensions and strides describe (checked by the caller's
    // shapes); all work is on the device's one stream.
    let status = unsafe {
        sys::cublasSetMathMode(*blas.handle(), sys::cublasMath_t::CUBLAS_DEFAULT_MATH)
            .result()
            .and_then(|()| match dtype {
                DType::F32 => result::sgemm_strided_batched(
                    *blas.handle(),
                    op(g.tb),
                    op(g.ta),
                    m,
                    n,
                    k,
                    &1.0f32,
                    pa as *const f32,
                    lda,
                    stride_a,
                    pb as *const f32,
                    ldb,
                    stride_b,
                    &0.0f32,
                    pc as *mut f32,
                    m,
                    stride_c,
                    batch,
                ),
                DType::F64 => result::dgemm_strided_batched(
                    *blas.handle(),
                    op(g.tb),
                    op(g.ta),
                    m,
                    n,
                    k,
                    &1.0f64,
                    pa as *const f64,
                    lda,
                    stride_a,
                    pb as *const f64,
                    ldb,
                    stride_b,
                    &0.0f64,
                    pc as *mut f64,
                    m,
                    stride_c,
                    batch,
                ),
            })
    };
    status.unwrap_or_else(|e| panic!("cuda:{}: cuBLAS gemm: {e:?}", dev.ordinal()));
    c
}

//! Matrix products through faer, for both element types.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::dtype::Element;
use crate::tensor::Tensor;

/// Products at least this large (m·n·k) use faer's own threads; smaller
/// ones in a batch run one per rayon task instead (one level at a time).
const PAR_GEMM_FLOPS: usize = 1 << 18;

/// `c = a' · b' (+ c when accumulate)`, all row-major: `a'` is `a` (m×k) or,
/// when `ta`, the transpose of `a` stored as k×m; likewise `b'` (k×n, or
/// n×k stored when `tb`). `parallel` lets faer use the rayon pool.
#[allow(clippy::too_many_arguments)]
pub fn gemm<T: Element>(
    m: usize,
    n: usize,
    k: usize,
    a: &[T],
    ta: bool,
    b: &[T],
    tb: bool,
    c: &mut [T],
    accumulate: bool,
    parallel: bool,
) {
    assert_eq!(
        a.len(),
        m * k,
        "gemm: lhs has {} values, expected {m}×{k}",
        a.len()
    );
    assert_eq!(
        b.len(),
        k * n,
        "gemm: rhs has {} values, expected {k}×{n}",
        b.len()
    );
    assert_eq!(
        c.len(),
        m * n,
        "gemm: output has {} values, expected {m}×{n}",
        c.len()
    );
    if m == 0 || n == 0 {
        return;
    }
    let lhs = if ta {
        MatRef::from_row_major_slice(a, k, m).transpose()
    } else {
        MatRef::from_row_major_slice(a, m, k)
    };
    let rhs = if tb {
        MatRef::from_row_major_slice(b, n, k).transpose()
    } else {
        MatRef::from_row_major_slice(b, k, n)
    };
    let dst = MatMut::from_row_major_slice_mut(c, m, n);
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    let parallel = parallel && m * n * k >= PAR_GEMM_FLOPS;
    let par = if parallel { Par::rayon(0) } else { Par::Seq };
    matmul(dst, beta, lhs, rhs, T::one(), par);
    if parallel {
        crate::simd::clear_upper_registers_everywhere();
    } else {
        crate::simd::clear_upper_registers();
    }
}

impl Tensor {
    /// Matrix product over the last two dimensions, batch dimensions
    /// broadcast (NumPy's `matmul`; 1-D operands are not promoted).
    pub fn matmul(&self, other: &Tensor) -> Tensor {
        self.matmul_t(other, false, false)
    }

    /// `matmul` with either operand's last two dimensions transposed,
    /// without copying it.
    pub fn matmul_t(&self, other: &Tensor, ta: bool, tb: bool) -> Tensor {
        let (a, b) = (self, other);
        assert!(
            a.ndim() >= 2 && b.ndim() >= 2,
            "matmul: operands need at least 2 dimensions, got {:?} and {:?}",
            a.shape(),
            b.shape()
        );
        assert_eq!(
            a.dtype(),
            b.dtype(),
            "matmul: element types differ ({} vs {})",
            a.dtype(),
            b.dtype()
        );
        assert_eq!(
            a.device(),
            b.device(),
            "matmul: tensors on different devices ({} vs {})",
            a.device(),
            b.device()
        );
        let (ar, ac) = (a.shape()[a.ndim() - 2], a.shape()[a.ndim() - 1]);
        let (br, bc) = (b.shape()[b.ndim() - 2], b.shape()[b.ndim() - 1]);
        let (m, k) = if ta { (ac, ar) } else { (ar, ac) };
        let (k2, n) = if tb { (bc, br) } else { (br, bc) };
        assert_eq!(
            k,
            k2,
            "matmul: inner dimensions differ for {:?}{} and {:?}{}",
            a.shape(),
            if ta { "ᵀ" } else { "" },
            b.shape(),
            if tb { "ᵀ" } else { "" }
        );
        let abatch = &a.shape()[..a.ndim() - 2];
        let bbatch = &b.shape()[..b.ndim() - 2];
        let batch_shape = crate::shape::broadcast_shapes(abatch, bbatch, "matmul");
        let nb: usize = batch_shape.iter().product();
        // A batch that neither matches nor is 1 (e.g. [2, 1] against [3])
        // is broadcast out to the full batch first.
        let expand = |t: &Tensor, tbatch: &[usize]| -> Tensor {
            let p: usize = tbatch.iter().product();
            if p == nb || p == 1 {
                t.clone()
            } else {
                let mut s = batch_shape.clone();
                s.extend_from_slice(&t.shape()[t.ndim() - 2..]);
                t.broadcast_to(&s)
            }
        };
        let (a, b) = (&expand(a, abatch), &expand(b, bbatch));
        let a_full = a.numel() == nb * m * k && nb > 1;
        let b_full = b.numel() == nb * k * n && nb > 1;
        let mut out_shape = batch_shape.clone();
        out_shape.extend([m, n]);
        #[cfg(feature = "cuda")]
        if let (Some(sa), Some(sb)) = (a.cuda_storage(), b.cuda_storage()) {
            let g = crate::cuda::matmul::Gemm {
                m,
                n,
                k,
                ta,
                tb,
                batch: nb,
                a_batched: a_full,
                b_batched: b_full,
            };
            return Tensor::from_cuda(crate::cuda::matmul::matmul(sa, sb, g), out_shape);
        }
        let data = crate::dispatch_dtype!(a.dtype(), T => {
            let (xa, xb) = (a.as_slice::<T>(), b.as_slice::<T>());
            let mut out = vec![T::default(); nb * m * n];
            let one = |i: usize, c: &mut [T], parallel: bool| {
                let sa = if a_full { i } else { 0 };
                let sb = if b_full { i } else { 0 };
                gemm(m, n, k, &xa[sa * m * k..(sa + 1) * m * k], ta, &xb[sb * k * n..(sb + 1) * k * n], tb, c, false, parallel);
            };
            if nb > 1 && m * n * k < PAR_GEMM_FLOPS {
                out.par_chunks_mut((m * n).max(1)).enumerate().for_each(|(i, c)| one(i, c, false));
            } else if m * n > 0 {
                out.chunks_mut(m * n).enumerate().for_each(|(i, c)| one(i, c, true));
            }
            T::into_storage(out)
        });
        Tensor::from_cpu(data, out_shape)
    }
}

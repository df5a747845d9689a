//! Matrix products on the host through faer, for both element types.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use crate::dtype::Element;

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
        crate::cpu::simd::clear_upper_registers_everywhere();
    } else {
        crate::cpu::simd::clear_upper_registers();
    }
}

/// `nb` products C (m×n) = A'·B' into a new buffer; an operand that is not
/// `*_batched` is the same matrix for every product. Small products run one
/// per rayon task, large ones one at a time on faer's threads.
#[allow(clippy::too_many_arguments)]
pub(crate) fn batched<T: Element>(
    xa: &[T],
    xb: &[T],
    (m, n, k): (usize, usize, usize),
    (ta, tb): (bool, bool),
    nb: usize,
    (a_full, b_full): (bool, bool),
) -> Vec<T> {
    let mut out = vec![T::default(); nb * m * n];
    let one = |i: usize, c: &mut [T], parallel: bool| {
        let sa = if a_full { i } else { 0 };
        let sb = if b_full { i } else { 0 };
        gemm(
            m,
            n,
            k,
            &xa[sa * m * k..(sa + 1) * m * k],
            ta,
            &xb[sb * k * n..(sb + 1) * k * n],
            tb,
            c,
            false,
            parallel,
        );
    };
    if nb > 1 && m * n * k < PAR_GEMM_FLOPS {
        out.par_chunks_mut((m * n).max(1))
            .enumerate()
            .for_each(|(i, c)| one(i, c, false));
    } else if m * n > 0 {
        out.chunks_mut(m * n)
            .enumerate()
            .for_each(|(i, c)| one(i, c, true));
    }
    out
}

//! Softmax and log-softmax on the host: the forward kernel, and the
//! backward rules composed of other ops.

use rayon::prelude::*;

use crate::dtype::Element;
use crate::tensor::Tensor;

/// Columns handled together: the kernel walks the rows of a block of
/// `BLOCK` neighbouring columns, so every memory access is contiguous even
/// when the softmax runs along a dimension of large stride.
const BLOCK: usize = 256;

/// The output buffer, written by parallel tasks at disjoint columns.
struct SharedOut<T>(*mut T);

// SAFETY: each task writes only the columns of its own (outer, block).
unsafe impl<T: Send> Send for SharedOut<T> {}
unsafe impl<T: Send> Sync for SharedOut<T> {}

impl<T> SharedOut<T> {
    /// A method (not the field) so closures capture the Sync wrapper.
    fn ptr(&self) -> *mut T {
        self.0
    }
}

fn softmax_col<T: Element>(c: &[T], out: &mut [T], log: bool) {
    let m = c.iter().fold(T::neg_infinity(), |a, &b| a.max(b));
    let m = if m.is_finite() { m } else { T::zero() };
    let s: T = c.iter().map(|&v| (v - m).exp()).sum();
    if log {
        let ls = s.ln() + m;
        out.iter_mut().zip(c).for_each(|(o, &v)| *o = v - ls);
    } else {
        out.iter_mut()
            .zip(c)
            .for_each(|(o, &v)| *o = (v - m).exp() / s);
    }
}

/// Softmax (or log-softmax) of `x` viewed as `[outer, r, inner]`, along r.
pub(crate) fn softmax_kernel<T: Element>(
    x: &[T],
    outer: usize,
    r: usize,
    inner: usize,
    log: bool,
) -> Vec<T> {
    let mut out = vec![T::zero(); x.len()];
    if x.is_empty() {
        return out;
    }
    let parallel = x.len() >= crate::cpu::par::PAR_THRESHOLD;
    if inner == 1 {
        // Each softmax is one contiguous row.
        if parallel {
            out.par_chunks_mut(r)
                .zip(x.par_chunks(r))
                .for_each(|(o, c)| softmax_col(c, o, log));
        } else {
            out.chunks_mut(r)
                .zip(x.chunks(r))
                .for_each(|(o, c)| softmax_col(c, o, log));
        }
        return out;
    }
    let blocks = inner.div_ceil(BLOCK);
    let shared = SharedOut(out.as_mut_ptr());
    let task = |t: usize| {
        let (o, b) = (t / blocks, t % blocks);
        let i0 = b * BLOCK;
        let len = BLOCK.min(inner - i0);
        let base = o * r * inner + i0;
        let row = |k: usize| &x[base + k * inner..base + k * inner + len];
        // SAFETY: rows of this task's block only; no other task touches them.
        let out_row = |k: usize| unsafe {
            std::slice::from_raw_parts_mut(shared.ptr().add(base + k * inner), len)
        };
        let mut m = vec![T::neg_infinity(); len];
        for k in 0..r {
            m.iter_mut().zip(row(k)).for_each(|(m, &v)| *m = m.max(v));
        }
        m.iter_mut()
            .filter(|m| !m.is_finite())
            .for_each(|m| *m = T::zero());
        let mut sum = vec![T::zero(); len];
        for k in 0..r {
            let o = out_row(k);
            for j in 0..len {
                let e = (row(k)[j] - m[j]).exp();
                sum[j] += e;
                o[j] = e;
            }
        }
        if log {
            let shift: Vec<T> = m.iter().zip(&sum).map(|(&m, &s)| m + s.ln()).collect();
            for k in 0..r {
                let o = out_row(k);
                o.iter_mut()
                    .zip(row(k))
                    .zip(&shift)
                    .for_each(|((o, &v), &sh)| *o = v - sh);
            }
        } else {
            let inv: Vec<T> = sum.iter().map(|&s| T::one() / s).collect();
            for k in 0..r {
                out_row(k).iter_mut().zip(&inv).for_each(|(o, &i)| *o *= i);
            }
        }
    };
    if parallel {
        (0..outer * blocks).into_par_iter().for_each(task);
    } else {
        (0..outer * blocks).for_each(task);
    }
    out
}

/// `y ⊙ (g − Σ g ⊙ y)` along `dim`, the gradient of softmax.
pub(crate) fn softmax_backward(y: &Tensor, g: &Tensor, dim: isize) -> Tensor {
    let gy = g.mul(y);
    let s = gy.sum(&[dim], true);
    gy.sub(&y.mul(&s))
}

/// `g − exp(y) ⊙ Σ g` along `dim`, the gradient of log-softmax.
pub(crate) fn log_softmax_backward(y: &Tensor, g: &Tensor, dim: isize) -> Tensor {
    let s = g.sum(&[dim], true);
    g.sub(&y.exp().mul(&s))
}

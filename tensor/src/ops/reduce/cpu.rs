//! Reductions on the host: sums accumulate in f64 over fixed-size chunks
//! combined in order, so results do not depend on the number of threads.

use rayon::prelude::*;

use crate::cpu::par::PAR_THRESHOLD;
use crate::descriptors::ReduceOp;
use crate::dtype::Element;
use crate::shape::split3;
use crate::storage::CpuStorage;
use crate::tensor::Tensor;

/// `op` of `x` over the sorted dims `d`: reduced dims that are not one
/// block are first moved to the end (a contiguous copy), the rest kept in
/// order.
pub(crate) fn reduce(x: &Tensor, d: &[usize], op: ReduceOp) -> CpuStorage {
    let contiguous_block = d.windows(2).all(|w| w[1] == w[0] + 1);
    let (src, lo, hi) = if contiguous_block {
        (x.clone(), d[0], d[d.len() - 1] + 1)
    } else {
        let mut perm: Vec<usize> = (0..x.ndim()).filter(|i| !d.contains(i)).collect();
        let kept = perm.len();
        perm.extend(d);
        (x.permute(&perm), kept, x.ndim())
    };
    let (outer, r, inner) = split3(src.shape(), lo, hi);
    crate::dispatch_dtype!(x.dtype(), T =>
        T::into_storage(reduce3(op, src.as_slice::<T>(), outer, r, inner)))
}

const CHUNK: usize = 1 << 14;

fn reduce_row<T: Element>(op: ReduceOp, x: &[T], r: usize, inner: usize, out: &mut [T]) {
    match op {
        ReduceOp::Sum | ReduceOp::Mean => {
            let mut acc = vec![0f64; inner];
            for k in 0..r {
                let row = &x[k * inner..(k + 1) * inner];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += v.to_f64_lossy();
                }
            }
            let scale = if op == ReduceOp::Mean {
                1.0 / r as f64
            } else {
                1.0
            };
            for (o, a) in out.iter_mut().zip(acc) {
                *o = T::from_f64_lossy(a * scale);
            }
        }
        ReduceOp::Max | ReduceOp::Min => {
            out.copy_from_slice(&x[..inner]);
            for k in 1..r {
                let row = &x[k * inner..(k + 1) * inner];
                for (o, &v) in out.iter_mut().zip(row) {
                    let better = if op == ReduceOp::Max { v > *o } else { v < *o };
                    if better || v.is_nan() {
                        *o = v;
                    }
                }
            }
        }
    }
}

/// Reduce `x` viewed as `[outer, r, inner]` over the middle axis.
pub(crate) fn reduce3<T: Element>(
    op: ReduceOp,
    x: &[T],
    outer: usize,
    r: usize,
    inner: usize,
) -> Vec<T> {
    assert!(
        r > 0 || matches!(op, ReduceOp::Sum | ReduceOp::Mean),
        "{op:?}: cannot reduce over an empty dimension"
    );
    let mut out = vec![T::zero(); outer * inner];
    if outer * inner == 0 {
        return out;
    }
    if r == 0 {
        if op == ReduceOp::Mean {
            out.iter_mut().for_each(|v| *v = T::nan());
        }
        return out;
    }
    let big = outer * r * inner >= PAR_THRESHOLD;
    if big && outer == 1 && inner == 1 && matches!(op, ReduceOp::Sum | ReduceOp::Mean) {
        // A full reduction: fixed chunks summed in parallel, combined in order.
        let partial: Vec<f64> = x
            .par_chunks(CHUNK)
            .map(|c| c.iter().map(|v| v.to_f64_lossy()).sum::<f64>())
            .collect();
        let s: f64 = partial.iter().sum();
        out[0] = T::from_f64_lossy(if op == ReduceOp::Mean {
            s / r as f64
        } else {
            s
        });
    } else if big && outer > 1 {
        out.par_chunks_mut(inner)
            .zip(x.par_chunks(r * inner))
            .for_each(|(o, xs)| reduce_row(op, xs, r, inner, o));
    } else if big && inner >= 2 * CHUNK / r.max(1) && inner > 1 {
        // outer == 1: split the inner axis.
        let cols = (inner / rayon::current_num_threads().max(1)).max(1);
        out.par_chunks_mut(cols).enumerate().for_each(|(ci, o)| {
            let c0 = ci * cols;
            let w = o.len();
            let mut sub = Vec::with_capacity(r * w);
            for k in 0..r {
                sub.extend_from_slice(&x[k * inner + c0..k * inner + c0 + w]);
            }
            reduce_row(op, &sub, r, w, o);
        });
    } else {
        for (o, xs) in out.chunks_mut(inner).zip(x.chunks(r * inner)) {
            reduce_row(op, xs, r, inner, o);
        }
    }
    out
}

pub(crate) fn argmax3<T: Element>(x: &[T], outer: usize, r: usize, inner: usize) -> Vec<T> {
    assert!(r > 0, "argmax: cannot reduce over an empty dimension");
    let mut out = vec![T::zero(); outer * inner];
    for o in 0..outer {
        for i in 0..inner {
            let mut best = 0;
            let mut bv = x[o * r * inner + i];
            for k in 1..r {
                let v = x[(o * r + k) * inner + i];
                if v > bv || (v.is_nan() && !bv.is_nan()) {
                    best = k;
                    bv = v;
                }
            }
            out[o * inner + i] = T::from_f64_lossy(best as f64);
        }
    }
    out
}

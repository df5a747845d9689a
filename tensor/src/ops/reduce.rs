//! Reductions over any set of dimensions, with or without keeping them.
//! Sums accumulate in f64 whatever the element type; partial sums are over
//! fixed-size chunks combined in order, so results do not depend on the
//! number of threads.

use rayon::prelude::*;

use crate::dtype::Element;
use crate::ops::elementwise::PAR_THRESHOLD;
use crate::shape::{normalize_dim, split3};
use crate::tensor::Tensor;

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    Sum,
    Mean,
    Max,
    Min,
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
fn reduce3<T: Element>(op: ReduceOp, x: &[T], outer: usize, r: usize, inner: usize) -> Vec<T> {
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

fn argmax3<T: Element>(x: &[T], outer: usize, r: usize, inner: usize) -> Vec<T> {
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

/// Sorted, de-duplicated dims; an empty list means all dims.
fn normalize_dims(dims: &[isize], ndim: usize, op: &str) -> Vec<usize> {
    if dims.is_empty() {
        return (0..ndim).collect();
    }
    let mut d: Vec<usize> = dims.iter().map(|&d| normalize_dim(d, ndim, op)).collect();
    d.sort_unstable();
    d.dedup();
    d
}

fn reduced_shape(shape: &[usize], dims: &[usize], keepdim: bool) -> Vec<usize> {
    shape
        .iter()
        .enumerate()
        .filter_map(|(i, &s)| {
            if dims.contains(&i) {
                keepdim.then_some(1)
            } else {
                Some(s)
            }
        })
        .collect()
}

impl Tensor {
    /// Reduce over `dims` (empty: all dimensions).
    pub fn reduce(&self, op: ReduceOp, dims: &[isize], keepdim: bool) -> Tensor {
        let name = format!("{op:?}");
        let d = normalize_dims(dims, self.ndim(), &name);
        let out_shape = reduced_shape(self.shape(), &d, keepdim);
        if self.ndim() == 0 {
            return self.clone();
        }
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            return Tensor::from_cuda(
                crate::cuda::reduce::reduce(s, self.shape(), &d, op),
                out_shape,
            );
        }
        let contiguous_block = d.windows(2).all(|w| w[1] == w[0] + 1);
        let (src, lo, hi) = if contiguous_block {
            (self.clone(), d[0], d[d.len() - 1] + 1)
        } else {
            // Move reduced dims to the end (a contiguous copy), keep the order of the rest.
            let mut perm: Vec<usize> = (0..self.ndim()).filter(|i| !d.contains(i)).collect();
            let kept = perm.len();
            perm.extend(&d);
            (self.permute(&perm), kept, self.ndim())
        };
        let (outer, r, inner) = split3(src.shape(), lo, hi);
        let data = crate::dispatch_dtype!(self.dtype(), T =>
            T::into_storage(reduce3(op, src.as_slice::<T>(), outer, r, inner)));
        Tensor::from_cpu(data, out_shape)
    }

    pub fn sum(&self, dims: &[isize], keepdim: bool) -> Tensor {
        self.reduce(ReduceOp::Sum, dims, keepdim)
    }
    pub fn mean(&self, dims: &[isize], keepdim: bool) -> Tensor {
        self.reduce(ReduceOp::Mean, dims, keepdim)
    }
    pub fn max(&self, dims: &[isize], keepdim: bool) -> Tensor {
        self.reduce(ReduceOp::Max, dims, keepdim)
    }
    pub fn min(&self, dims: &[isize], keepdim: bool) -> Tensor {
        self.reduce(ReduceOp::Min, dims, keepdim)
    }
    /// Sum of all elements, as a 0-d tensor.
    pub fn sum_all(&self) -> Tensor {
        self.sum(&[], false)
    }
    pub fn mean_all(&self) -> Tensor {
        self.mean(&[], false)
    }

    /// Index of the largest value along `dim` (first one on ties), as values
    /// of the tensor's own element type.
    pub fn argmax(&self, dim: isize, keepdim: bool) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "argmax");
        let out_shape = reduced_shape(self.shape(), &[d], keepdim);
        let (outer, r, inner) = split3(self.shape(), d, d + 1);
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            assert!(r > 0, "argmax: cannot reduce over an empty dimension");
            return Tensor::from_cuda(crate::cuda::reduce::argmax(s, outer, r, inner), out_shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T =>
            T::into_storage(argmax3(self.as_slice::<T>(), outer, r, inner)));
        Tensor::from_cpu(data, out_shape)
    }

    /// Sum a broadcast result back down to `shape` (the backward of
    /// broadcasting).
    pub fn sum_to_shape(&self, shape: &[usize]) -> Tensor {
        if self.shape() == shape {
            return self.clone();
        }
        let nd = self.ndim();
        assert!(
            shape.len() <= nd,
            "sum_to_shape: {:?} is not a broadcast of {shape:?}",
            self.shape()
        );
        let off = nd - shape.len();
        let dims: Vec<isize> = (0..nd)
            .filter(|&i| i < off || (shape[i - off] == 1 && self.shape()[i] != 1))
            .map(|i| i as isize)
            .collect();
        let reduced = if dims.is_empty() {
            self.clone()
        } else {
            self.sum(&dims, true)
        };
        reduced.reshape(shape)
    }
}

//! Softmax and log-softmax along a dimension, and their backward kernels.

use rayon::prelude::*;

use crate::dtype::Element;
use crate::shape::{normalize_dim, split3};
use crate::tensor::Tensor;

/// Apply `f(column_in, column_out)` to every column of `x` viewed as
/// `[outer, r, inner]` (a column runs along r with stride inner).
fn columns<T: Element, F>(x: &[T], outer: usize, r: usize, inner: usize, f: F) -> Vec<T>
where
    F: Fn(&[T], usize, &mut [T]) + Sync,
{
    let mut out = vec![T::zero(); x.len()];
    if x.is_empty() {
        return out;
    }
    let block = |o: usize, ob: &mut [T]| {
        let xb = &x[o * r * inner..(o + 1) * r * inner];
        let mut col = vec![T::zero(); r];
        let mut res = vec![T::zero(); r];
        for i in 0..inner {
            for k in 0..r {
                col[k] = xb[k * inner + i];
            }
            f(&col, i, &mut res);
            for k in 0..r {
                ob[k * inner + i] = res[k];
            }
        }
    };
    if x.len() >= crate::ops::elementwise::PAR_THRESHOLD && outer > 1 {
        out.par_chunks_mut(r * inner)
            .enumerate()
            .for_each(|(o, ob)| block(o, ob));
    } else {
        out.chunks_mut(r * inner)
            .enumerate()
            .for_each(|(o, ob)| block(o, ob));
    }
    out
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

impl Tensor {
    fn softmax_impl(&self, dim: isize, log: bool) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "softmax");
        let (outer, r, inner) = split3(self.shape(), d, d + 1);
        let data = crate::dispatch_dtype!(self.dtype(), T => T::into_storage(
            columns(self.as_slice::<T>(), outer, r, inner, |c, _, o| softmax_col(c, o, log))));
        Tensor::from_cpu(data, self.shape().to_vec())
    }

    pub fn softmax(&self, dim: isize) -> Tensor {
        self.softmax_impl(dim, false)
    }

    pub fn log_softmax(&self, dim: isize) -> Tensor {
        self.softmax_impl(dim, true)
    }

    /// Gradient of softmax given its output `y = self` and upstream `g`:
    /// `y ⊙ (g − Σ g ⊙ y)`.
    pub fn softmax_backward(&self, g: &Tensor, dim: isize) -> Tensor {
        let gy = g.mul(self);
        let s = gy.sum(&[dim], true);
        gy.sub(&self.mul(&s))
    }

    /// Gradient of log-softmax given its output `y = self` and upstream `g`:
    /// `g − exp(y) ⊙ Σ g`.
    pub fn log_softmax_backward(&self, g: &Tensor, dim: isize) -> Tensor {
        let s = g.sum(&[dim], true);
        g.sub(&self.exp().mul(&s))
    }
}

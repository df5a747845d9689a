//! Reductions over any set of dimensions, with or without keeping them.
//! Sums accumulate in f64 whatever the element type; partial sums are over
//! fixed-size chunks combined in order, so results do not depend on the
//! number of threads.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::descriptors::ReduceOp;
use crate::dtype::Element;
use crate::ops::dispatch::{operands, Operands};
use crate::shape::{normalize_dim, split3};
use crate::tensor::Tensor;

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
        match operands(&name, [self]) {
            Operands::Cpu([x]) => Tensor::from_cpu(cpu::reduce(x, &d, op), out_shape),
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                Tensor::from_cuda(cuda::reduce(x, self.shape(), &d, op), out_shape)
            }
        }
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
        match operands("argmax", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T =>
                    T::into_storage(cpu::argmax3(x.as_slice::<T>(), outer, r, inner)));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                assert!(r > 0, "argmax: cannot reduce over an empty dimension");
                Tensor::from_cuda(cuda::argmax(x, outer, r, inner), out_shape)
            }
        }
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

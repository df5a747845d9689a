//! Shape operations. Every result is contiguous: permute, narrow and friends
//! copy, which keeps every kernel simple and every buffer row-major.

use rayon::prelude::*;

use crate::dtype::Element;
use crate::ops::elementwise::PAR_THRESHOLD;
use crate::shape::{normalize_dim, split3, strides};
use crate::tensor::Tensor;

/// How `pad` fills the new border.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum PadMode {
    Zeros,
    /// Repeat the edge value (PyTorch's `replicate`).
    Replicate,
}

fn permute_kernel<T: Element>(x: &[T], shape: &[usize], perm: &[usize]) -> Vec<T> {
    let nd = shape.len();
    let in_strides = strides(shape);
    let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
    let src_strides: Vec<usize> = perm.iter().map(|&p| in_strides[p]).collect();
    let n = x.len();
    let mut out = vec![T::zero(); n];
    if n == 0 {
        return out;
    }
    let last = out_shape[nd - 1];
    let ls = src_strides[nd - 1];
    let row = |r: usize, o: &mut [T]| {
        let (mut off, mut rem) = (0, r);
        for d in (0..nd - 1).rev() {
            off += (rem % out_shape[d]) * src_strides[d];
            rem /= out_shape[d];
        }
        for (j, o) in o.iter_mut().enumerate() {
            *o = x[off + j * ls];
        }
    };
    if n >= PAR_THRESHOLD {
        out.par_chunks_mut(last)
            .enumerate()
            .for_each(|(r, o)| row(r, o));
    } else {
        out.chunks_mut(last)
            .enumerate()
            .for_each(|(r, o)| row(r, o));
    }
    out
}

/// For each output position along one dim of a padded tensor, the source
/// index, or None for a zero.
fn pad_source(i: usize, before: usize, size: usize, mode: PadMode) -> Option<usize> {
    let j = i as isize - before as isize;
    if j >= 0 && (j as usize) < size {
        Some(j as usize)
    } else {
        match mode {
            PadMode::Zeros => None,
            PadMode::Replicate => Some(j.clamp(0, size as isize - 1) as usize),
        }
    }
}

fn pad_kernel<T: Element>(
    x: &[T],
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> Vec<T> {
    let out_shape: Vec<usize> = shape
        .iter()
        .zip(pads)
        .map(|(&s, &(a, b))| s + a + b)
        .collect();
    let n: usize = out_shape.iter().product();
    let mut out = vec![T::zero(); n];
    if n == 0 || x.is_empty() {
        return out;
    }
    let nd = shape.len();
    let st = strides(shape);
    let last = out_shape[nd - 1];
    let row = |r: usize, o: &mut [T]| {
        let (mut off, mut rem) = (0, r);
        for d in (0..nd - 1).rev() {
            let i = rem % out_shape[d];
            rem /= out_shape[d];
            match pad_source(i, pads[d].0, shape[d], mode) {
                Some(j) => off += j * st[d],
                None => return,
            }
        }
        // The last dim: the source row copied whole between its pads (zeros
        // already, or the edge values repeated).
        let (before, size) = (pads[nd - 1].0, shape[nd - 1]);
        let src = &x[off..off + size];
        let (head, rest) = o.split_at_mut(before);
        let (middle, tail) = rest.split_at_mut(size);
        middle.copy_from_slice(src);
        if mode == PadMode::Replicate {
            head.fill(src[0]);
            tail.fill(src[size - 1]);
        }
    };
    if n >= PAR_THRESHOLD {
        out.par_chunks_mut(last)
            .enumerate()
            .for_each(|(r, o)| row(r, o));
    } else {
        out.chunks_mut(last)
            .enumerate()
            .for_each(|(r, o)| row(r, o));
    }
    out
}

/// The gradient of `pad`: each output gradient added back to its source.
fn pad_backward_kernel<T: Element>(
    g: &[T],
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> Vec<T> {
    let out_shape: Vec<usize> = shape
        .iter()
        .zip(pads)
        .map(|(&s, &(a, b))| s + a + b)
        .collect();
    let mut dx = vec![T::zero(); shape.iter().product()];
    if dx.is_empty() {
        return dx;
    }
    let nd = shape.len();
    let st = strides(shape);
    let mut idx = vec![0usize; nd];
    for &gv in g {
        let mut off = Some(0);
        for d in 0..nd {
            off = match (off, pad_source(idx[d], pads[d].0, shape[d], mode)) {
                (Some(o), Some(j)) => Some(o + j * st[d]),
                _ => None,
            };
        }
        if let Some(o) = off {
            dx[o] += gv;
        }
        for d in (0..nd).rev() {
            idx[d] += 1;
            if idx[d] < out_shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    dx
}

impl Tensor {
    /// Reorder dimensions: output dim i is input dim `perm[i]`.
    pub fn permute(&self, perm: &[usize]) -> Tensor {
        let nd = self.ndim();
        let mut seen = vec![false; nd];
        assert!(
            perm.len() == nd
                && perm
                    .iter()
                    .all(|&p| p < nd && !std::mem::replace(&mut seen[p], true)),
            "permute: {perm:?} is not a permutation of {nd} dimensions"
        );
        if perm.iter().enumerate().all(|(i, &p)| i == p) {
            return self.clone();
        }
        let out_shape: Vec<usize> = perm.iter().map(|&p| self.shape()[p]).collect();
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            return Tensor::from_cuda(
                crate::cuda::shape::permute(s, self.shape(), perm),
                out_shape,
            );
        }
        let data = crate::dispatch_dtype!(self.dtype(), T =>
            T::into_storage(permute_kernel(self.as_slice::<T>(), self.shape(), perm)));
        Tensor::from_cpu(data, out_shape)
    }

    /// Swap two dimensions.
    pub fn transpose(&self, a: isize, b: isize) -> Tensor {
        let (a, b) = (
            normalize_dim(a, self.ndim(), "transpose"),
            normalize_dim(b, self.ndim(), "transpose"),
        );
        let mut perm: Vec<usize> = (0..self.ndim()).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }

    /// Insert a dimension of size 1 at `dim` (0..=ndim).
    pub fn unsqueeze(&self, dim: usize) -> Tensor {
        assert!(dim <= self.ndim(), "unsqueeze: dim {dim} > {}", self.ndim());
        let mut s = self.shape().to_vec();
        s.insert(dim, 1);
        self.reshape(&s)
    }

    /// Remove a dimension of size 1.
    pub fn squeeze(&self, dim: isize) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "squeeze");
        assert_eq!(
            self.shape()[d],
            1,
            "squeeze: dim {d} of {:?} is not 1",
            self.shape()
        );
        let mut s = self.shape().to_vec();
        s.remove(d);
        self.reshape(&s)
    }

    /// `len` entries of dimension `dim` starting at `start`.
    pub fn narrow(&self, dim: isize, start: usize, len: usize) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "narrow");
        let size = self.shape()[d];
        assert!(
            start + len <= size,
            "narrow: range {start}..{} out of bounds for dim {d} of size {size} (shape {:?})",
            start + len,
            self.shape()
        );
        let (outer, _, inner) = split3(self.shape(), d, d + 1);
        let mut out_shape = self.shape().to_vec();
        out_shape[d] = len;
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            let y = crate::cuda::shape::narrow(s, self.shape(), d, start, len);
            return Tensor::from_cuda(y, out_shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let mut out = Vec::with_capacity(outer * len * inner);
            for o in 0..outer {
                let base = (o * size + start) * inner;
                out.extend_from_slice(&x[base..base + len * inner]);
            }
            T::into_storage(out)
        });
        Tensor::from_cpu(data, out_shape)
    }

    /// The entries of dimension `dim` at `indices`, in that order.
    pub fn index_select(&self, dim: isize, indices: &[usize]) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "index_select");
        let size = self.shape()[d];
        if let Some(bad) = indices.iter().find(|&&i| i >= size) {
            panic!("index_select: index {bad} out of range for dim {d} of size {size}");
        }
        let (outer, _, inner) = split3(self.shape(), d, d + 1);
        let mut out_shape = self.shape().to_vec();
        out_shape[d] = indices.len();
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            let y = crate::cuda::shape::index_select(s, outer, size, inner, indices);
            return Tensor::from_cuda(y, out_shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let mut out = Vec::with_capacity(outer * indices.len() * inner);
            for o in 0..outer {
                for &i in indices {
                    let base = (o * size + i) * inner;
                    out.extend_from_slice(&x[base..base + inner]);
                }
            }
            T::into_storage(out)
        });
        Tensor::from_cpu(data, out_shape)
    }

    /// The gradient of `index_select`: rows of `self` added into a zero
    /// tensor of `size` entries along `dim` at `indices`.
    pub fn index_add_into(&self, dim: isize, indices: &[usize], size: usize) -> Tensor {
        let d = normalize_dim(dim, self.ndim(), "index_add");
        assert_eq!(
            self.shape()[d],
            indices.len(),
            "index_add: {} rows for {} indices",
            self.shape()[d],
            indices.len()
        );
        let (outer, _, inner) = split3(self.shape(), d, d + 1);
        let mut out_shape = self.shape().to_vec();
        out_shape[d] = size;
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            if let Some(bad) = indices.iter().find(|&&i| i >= size) {
                panic!("index_add: index {bad} out of range for dim {d} of size {size}");
            }
            let y = crate::cuda::shape::index_add(s, outer, size, inner, indices);
            return Tensor::from_cuda(y, out_shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => {
            let g = self.as_slice::<T>();
            let mut out = vec![T::default(); outer * size * inner];
            for o in 0..outer {
                for (k, &i) in indices.iter().enumerate() {
                    let src = &g[(o * indices.len() + k) * inner..][..inner];
                    let dst = &mut out[(o * size + i) * inner..][..inner];
                    dst.iter_mut().zip(src).for_each(|(a, &b)| *a += b);
                }
            }
            T::into_storage(out)
        });
        Tensor::from_cpu(data, out_shape)
    }

    /// Join tensors along an existing dimension.
    pub fn cat(tensors: &[&Tensor], dim: isize) -> Tensor {
        assert!(!tensors.is_empty(), "cat: no tensors");
        let first = tensors[0];
        let d = normalize_dim(dim, first.ndim(), "cat");
        for t in tensors {
            assert!(
                t.ndim() == first.ndim()
                    && t.dtype() == first.dtype()
                    && t.shape()
                        .iter()
                        .zip(first.shape())
                        .enumerate()
                        .all(|(i, (a, b))| i == d || a == b),
                "cat: shapes {:?} and {:?} ({} and {}) do not join along dim {d}",
                first.shape(),
                t.shape(),
                first.dtype(),
                t.dtype()
            );
            assert_eq!(
                t.device(),
                first.device(),
                "cat: tensors on different devices ({} vs {})",
                first.device(),
                t.device()
            );
        }
        let total: usize = tensors.iter().map(|t| t.shape()[d]).sum();
        let mut out_shape = first.shape().to_vec();
        out_shape[d] = total;
        let (outer, _, inner) = split3(first.shape(), d, d + 1);
        #[cfg(feature = "cuda")]
        if first.cuda_storage().is_some() {
            let parts: Vec<_> = tensors
                .iter()
                .map(|t| (t.cuda_storage().expect("same device"), t.shape()[d] * inner))
                .collect();
            return Tensor::from_cuda(crate::cuda::shape::cat(&parts, outer), out_shape);
        }
        let data = crate::dispatch_dtype!(first.dtype(), T => {
            let mut out = Vec::with_capacity(outer * total * inner);
            for o in 0..outer {
                for t in tensors {
                    let w = t.shape()[d] * inner;
                    out.extend_from_slice(&t.as_slice::<T>()[o * w..(o + 1) * w]);
                }
            }
            T::into_storage(out)
        });
        Tensor::from_cpu(data, out_shape)
    }

    /// Join tensors of equal shape along a new dimension.
    pub fn stack(tensors: &[&Tensor], dim: usize) -> Tensor {
        assert!(!tensors.is_empty(), "stack: no tensors");
        let us: Vec<Tensor> = tensors.iter().map(|t| t.unsqueeze(dim)).collect();
        Tensor::cat(&us.iter().collect::<Vec<_>>(), dim as isize)
    }

    /// Pad each dimension by `(before, after)` entries; `pads` has one pair
    /// per dimension.
    pub fn pad(&self, pads: &[(usize, usize)], mode: PadMode) -> Tensor {
        assert_eq!(
            pads.len(),
            self.ndim(),
            "pad: {} pairs for {} dimensions",
            pads.len(),
            self.ndim()
        );
        assert!(
            mode == PadMode::Zeros || self.numel() > 0 || pads.iter().all(|&(a, b)| a + b == 0),
            "pad: cannot replicate the edge of an empty tensor {:?}",
            self.shape()
        );
        if self.ndim() == 0 {
            return self.clone();
        }
        let out_shape: Vec<usize> = self
            .shape()
            .iter()
            .zip(pads)
            .map(|(&s, &(a, b))| s + a + b)
            .collect();
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            let y = crate::cuda::shape::pad(s, self.shape(), pads, mode);
            return Tensor::from_cuda(y, out_shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T =>
            T::into_storage(pad_kernel(self.as_slice::<T>(), self.shape(), pads, mode)));
        Tensor::from_cpu(data, out_shape)
    }

    /// The gradient of `pad` given the gradient of its output; `input_shape`
    /// is the shape before padding.
    pub fn pad_backward(
        &self,
        input_shape: &[usize],
        pads: &[(usize, usize)],
        mode: PadMode,
    ) -> Tensor {
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            let y = crate::cuda::shape::pad_backward(s, input_shape, pads, mode);
            return Tensor::from_cuda(y, input_shape.to_vec());
        }
        let data = crate::dispatch_dtype!(self.dtype(), T =>
            T::into_storage(pad_backward_kernel(self.as_slice::<T>(), input_shape, pads, mode)));
        Tensor::from_cpu(data, input_shape.to_vec())
    }

    /// Reverse the order along each of `dims`.
    pub fn flip(&self, dims: &[isize]) -> Tensor {
        let nd = self.ndim();
        let fl: Vec<bool> = {
            let mut f = vec![false; nd];
            for &d in dims {
                f[normalize_dim(d, nd, "flip")] = true;
            }
            f
        };
        if nd == 0 {
            return self.clone();
        }
        let shape = self.shape().to_vec();
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            return Tensor::from_cuda(crate::cuda::shape::flip(s, &shape, &fl), shape);
        }
        let st = strides(&shape);
        let n = self.numel();
        let data = crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let mut out = vec![T::default(); n];
            if n > 0 {
                let last = shape[nd - 1];
                out.chunks_mut(last).enumerate().for_each(|(r, o)| {
                    let (mut off, mut rem) = (0, r);
                    for d in (0..nd - 1).rev() {
                        let i = rem % shape[d];
                        rem /= shape[d];
                        off += if fl[d] { shape[d] - 1 - i } else { i } * st[d];
                    }
                    for (j, o) in o.iter_mut().enumerate() {
                        *o = x[off + if fl[nd - 1] { last - 1 - j } else { j }];
                    }
                });
            }
            T::into_storage(out)
        });
        Tensor::from_cpu(data, shape)
    }

    /// Materialise a broadcast of this tensor to `shape`.
    pub fn broadcast_to(&self, shape: &[usize]) -> Tensor {
        if self.shape() == shape {
            return self.clone();
        }
        #[cfg(feature = "cuda")]
        if let Some(s) = self.cuda_storage() {
            let out = crate::shape::broadcast_shapes(shape, self.shape(), "broadcast_to");
            let y = crate::cuda::shape::broadcast_to(s, self.shape(), &out);
            return Tensor::from_cuda(y, out);
        }
        Tensor::zeros(shape, self.dtype())
            .to_device(self.device())
            .add(self)
    }
}

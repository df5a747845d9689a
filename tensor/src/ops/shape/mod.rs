//! Shape operations. Every result is contiguous: permute, narrow and friends
//! copy, which keeps every kernel simple and every buffer row-major.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::descriptors::PadMode;
use crate::dtype::Element;
use crate::ops::dispatch::{operands, same_device, Operands};
use crate::shape::{normalize_dim, split3};
use crate::tensor::Tensor;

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
        match operands("permute", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T =>
                    T::into_storage(cpu::permute_kernel(x.as_slice::<T>(), x.shape(), perm)));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                Tensor::from_cuda(cuda::permute(x, self.shape(), perm), out_shape)
            }
        }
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
        match operands("narrow", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::narrow(x.as_slice::<T>(), (outer, size, inner), start, len)));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                Tensor::from_cuda(cuda::narrow(x, self.shape(), d, start, len), out_shape)
            }
        }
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
        match operands("index_select", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::index_select(x.as_slice::<T>(), (outer, size, inner), indices)));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => Tensor::from_cuda(
                cuda::index_select(x, outer, size, inner, indices),
                out_shape,
            ),
        }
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
        if let Some(bad) = indices.iter().find(|&&i| i >= size) {
            panic!("index_add: index {bad} out of range for dim {d} of size {size}");
        }
        match operands("index_add", [self]) {
            Operands::Cpu([g]) => {
                let data = crate::dispatch_dtype!(g.dtype(), T => T::into_storage(
                    cpu::index_add(g.as_slice::<T>(), (outer, size, inner), indices)));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([g]) => {
                Tensor::from_cuda(cuda::index_add(g, outer, size, inner, indices), out_shape)
            }
        }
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
        }
        same_device("cat", tensors);
        let total: usize = tensors.iter().map(|t| t.shape()[d]).sum();
        let mut out_shape = first.shape().to_vec();
        out_shape[d] = total;
        let (outer, _, inner) = split3(first.shape(), d, d + 1);
        // One device for all (checked above): dispatched on the first.
        match operands("cat", [first]) {
            Operands::Cpu(_) => {
                let data = crate::dispatch_dtype!(first.dtype(), T => {
                    let parts: Vec<(&[T], usize)> =
                        tensors.iter().map(|t| (t.as_slice::<T>(), t.shape()[d] * inner)).collect();
                    T::into_storage(cpu::cat(&parts, outer))
                });
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda(_) => {
                let parts: Vec<_> = tensors
                    .iter()
                    .map(|t| {
                        (
                            t.cuda_storage().expect("checked: one device"),
                            t.shape()[d] * inner,
                        )
                    })
                    .collect();
                Tensor::from_cuda(cuda::cat(&parts, outer), out_shape)
            }
        }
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
        match operands("pad", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T =>
                    T::into_storage(cpu::pad_kernel(x.as_slice::<T>(), x.shape(), pads, mode)));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                Tensor::from_cuda(cuda::pad(x, self.shape(), pads, mode), out_shape)
            }
        }
    }

    /// The gradient of `pad` given the gradient of its output; `input_shape`
    /// is the shape before padding.
    pub fn pad_backward(
        &self,
        input_shape: &[usize],
        pads: &[(usize, usize)],
        mode: PadMode,
    ) -> Tensor {
        match operands("pad_backward", [self]) {
            Operands::Cpu([g]) => {
                let data = crate::dispatch_dtype!(g.dtype(), T => T::into_storage(
                    cpu::pad_backward_kernel(g.as_slice::<T>(), input_shape, pads, mode)));
                Tensor::from_cpu(data, input_shape.to_vec())
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([g]) => Tensor::from_cuda(
                cuda::pad_backward(g, input_shape, pads, mode),
                input_shape.to_vec(),
            ),
        }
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
        match operands("flip", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T =>
                    T::into_storage(cpu::flip(x.as_slice::<T>(), &shape, &fl)));
                Tensor::from_cpu(data, shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => Tensor::from_cuda(cuda::flip(x, &shape, &fl), shape),
        }
    }

    /// Materialise a broadcast of this tensor to `shape`.
    pub fn broadcast_to(&self, shape: &[usize]) -> Tensor {
        if self.shape() == shape {
            return self.clone();
        }
        match operands("broadcast_to", [self]) {
            // A sum with zeros of the target shape broadcasts on the host.
            Operands::Cpu([x]) => Tensor::zeros(shape, x.dtype()).add(x),
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => {
                let out = crate::shape::broadcast_shapes(shape, self.shape(), "broadcast_to");
                Tensor::from_cuda(cuda::broadcast_to(x, self.shape(), &out), out)
            }
        }
    }
}

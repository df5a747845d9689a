//! Shape ops: their gradients move values back to where they came from.

use tensor::{PadMode, Tensor};

use crate::Var;

impl Var {
    /// The same elements in `shape` (same count, row-major order).
    pub fn reshape(&self, shape: &[usize]) -> Var {
        let old = self.shape();
        Var::from_op("reshape", self.value().reshape(shape), &[self], move |g| {
            vec![Some(g.reshape(&old))]
        })
    }

    /// As [`Var::reshape`], one dimension given as `-1` and inferred.
    pub fn reshape_infer(&self, shape: &[isize]) -> Var {
        let s = self.value().reshape_infer(shape).shape().to_vec();
        self.reshape(&s)
    }

    /// Reorder the dimensions: dimension `i` of the result is `perm[i]` of
    /// the input (as `torch.permute`).
    pub fn permute(&self, perm: &[usize]) -> Var {
        let mut inverse = vec![0; perm.len()];
        for (i, &p) in perm.iter().enumerate() {
            inverse[p] = i;
        }
        Var::from_op("permute", self.value().permute(perm), &[self], move |g| {
            vec![Some(g.permute(&inverse))]
        })
    }

    /// Swap dimensions `a` and `b` (negative counts from the end).
    pub fn transpose(&self, a: isize, b: isize) -> Var {
        let nd = self.value().ndim();
        let (a, b) = (
            tensor::shape::normalize_dim(a, nd, "transpose"),
            tensor::shape::normalize_dim(b, nd, "transpose"),
        );
        let mut perm: Vec<usize> = (0..nd).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }

    /// Insert a dimension of size 1 at `dim`.
    pub fn unsqueeze(&self, dim: usize) -> Var {
        let s = self.value().unsqueeze(dim).shape().to_vec();
        self.reshape(&s)
    }

    /// Remove dimension `dim`, which must have size 1.
    pub fn squeeze(&self, dim: isize) -> Var {
        let s = self.value().squeeze(dim).shape().to_vec();
        self.reshape(&s)
    }

    /// Elements `start..start + len` along `dim` (as `torch.narrow`); the
    /// gradient is zero outside the slice.
    pub fn narrow(&self, dim: isize, start: usize, len: usize) -> Var {
        let x = self.value();
        let d = tensor::shape::normalize_dim(dim, x.ndim(), "narrow");
        let size = x.shape()[d];
        let nd = x.ndim();
        Var::from_op("narrow", x.narrow(dim, start, len), &[self], move |g| {
            let mut pads = vec![(0, 0); nd];
            pads[d] = (start, size - start - len);
            vec![Some(g.pad(&pads, PadMode::Zeros))]
        })
    }

    /// The slices `indices` along `dim`, in that order (repeats allowed: their
    /// gradients add up).
    pub fn index_select(&self, dim: isize, indices: &[usize]) -> Var {
        let x = self.value();
        let d = tensor::shape::normalize_dim(dim, x.ndim(), "index_select");
        let size = x.shape()[d];
        let idx = indices.to_vec();
        Var::from_op(
            "index_select",
            x.index_select(dim, indices),
            &[self],
            move |g| vec![Some(g.index_add_into(d as isize, &idx, size))],
        )
    }

    /// Concatenate along `dim`; the sizes may differ only there. Each input
    /// gets its slice of the gradient.
    pub fn cat(vars: &[&Var], dim: isize) -> Var {
        let values: Vec<Tensor> = vars.iter().map(|v| v.value()).collect();
        let d = tensor::shape::normalize_dim(dim, values[0].ndim(), "cat");
        let sizes: Vec<usize> = values.iter().map(|v| v.shape()[d]).collect();
        let y = Tensor::cat(&values.iter().collect::<Vec<_>>(), dim);
        Var::from_op("cat", y, vars, move |g| {
            let mut start = 0;
            sizes
                .iter()
                .map(|&s| {
                    let part = g.narrow(d as isize, start, s);
                    start += s;
                    Some(part)
                })
                .collect()
        })
    }

    /// Stack values of one shape along a new dimension `dim`.
    pub fn stack(vars: &[&Var], dim: usize) -> Var {
        let us: Vec<Var> = vars.iter().map(|v| v.unsqueeze(dim)).collect();
        Var::cat(&us.iter().collect::<Vec<_>>(), dim as isize)
    }

    /// Pad each dimension by `(before, after)`, with zeros or the edge value.
    pub fn pad(&self, pads: &[(usize, usize)], mode: PadMode) -> Var {
        let x = self.value();
        let shape = x.shape().to_vec();
        let p = pads.to_vec();
        Var::from_op("pad", x.pad(pads, mode), &[self], move |g| {
            vec![Some(g.pad_backward(&shape, &p, mode))]
        })
    }

    /// Reverse the order of the elements along each of `dims`.
    pub fn flip(&self, dims: &[isize]) -> Var {
        let d = dims.to_vec();
        Var::from_op("flip", self.value().flip(dims), &[self], move |g| {
            vec![Some(g.flip(&d))]
        })
    }

    /// Broadcast to `shape` (NumPy rules); the gradient is summed back.
    pub fn broadcast_to(&self, shape: &[usize]) -> Var {
        let old = self.shape();
        Var::from_op(
            "broadcast_to",
            self.value().broadcast_to(shape),
            &[self],
            move |g| vec![Some(g.sum_to_shape(&old))],
        )
    }
}

//! Shape ops: their gradients move values back to where they came from.

use tensor::{PadMode, Tensor};

use crate::Var;

impl Var {
    /// The same elements in `shape` (same count, row-major order).
    pub fn reshape(&self, shape: &[usize]) -> Var {
        let old = self.shape();
        let gold = old.clone();
        Var::from_op_with_graph(
            "reshape",
            self.value().reshape(shape),
            &[self],
            move |g| vec![Some(g.reshape(&old))],
            move |g, _| vec![Some(g.reshape(&gold))],
        )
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
        let ginverse = inverse.clone();
        Var::from_op_with_graph(
            "permute",
            self.value().permute(perm),
            &[self],
            move |g| vec![Some(g.permute(&inverse))],
            move |g, _| vec![Some(g.permute(&ginverse))],
        )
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
        let mut pads = vec![(0, 0); nd];
        pads[d] = (start, size - start - len);
        let gpads = pads.clone();
        Var::from_op_with_graph(
            "narrow",
            x.narrow(dim, start, len),
            &[self],
            move |g| vec![Some(g.pad(&pads, PadMode::Zeros))],
            move |g, _| vec![Some(g.pad(&gpads, PadMode::Zeros))],
        )
    }

    /// The slices `indices` along `dim`, in that order (repeats allowed: their
    /// gradients add up).
    pub fn index_select(&self, dim: isize, indices: &[usize]) -> Var {
        let x = self.value();
        let d = tensor::shape::normalize_dim(dim, x.ndim(), "index_select");
        let size = x.shape()[d];
        let idx = indices.to_vec();
        let gidx = idx.clone();
        Var::from_op_with_graph(
            "index_select",
            x.index_select(dim, indices),
            &[self],
            move |g| vec![Some(g.index_add_into(d as isize, &idx, size))],
            move |g, _| vec![Some(g.index_add_into(d as isize, &gidx, size))],
        )
    }

    /// The adjoint of [`Var::index_select`]: a value whose dimension `dim`
    /// has `size` slices, slice `indices[k]` the sum of the slices `k` of
    /// `self` that name it (zero where none does). The gradient selects.
    pub fn index_add_into(&self, dim: isize, indices: &[usize], size: usize) -> Var {
        let idx = indices.to_vec();
        let gidx = idx.clone();
        Var::from_op_with_graph(
            "index_add_into",
            self.value().index_add_into(dim, indices, size),
            &[self],
            move |g| vec![Some(g.index_select(dim, &idx))],
            move |g, _| vec![Some(g.index_select(dim, &gidx))],
        )
    }

    /// Concatenate along `dim`; the sizes may differ only there. Each input
    /// gets its slice of the gradient.
    pub fn cat(vars: &[&Var], dim: isize) -> Var {
        let values: Vec<Tensor> = vars.iter().map(|v| v.value()).collect();
        let d = tensor::shape::normalize_dim(dim, values[0].ndim(), "cat");
        let sizes: Vec<usize> = values.iter().map(|v| v.shape()[d]).collect();
        let y = Tensor::cat(&values.iter().collect::<Vec<_>>(), dim);
        let gsizes = sizes.clone();
        Var::from_op_with_graph(
            "cat",
            y,
            vars,
            move |g| {
                let mut start = 0;
                sizes
                    .iter()
                    .map(|&s| {
                        let part = g.narrow(d as isize, start, s);
                        start += s;
                        Some(part)
                    })
                    .collect()
            },
            move |g, _| {
                let mut start = 0;
                gsizes
                    .iter()
                    .map(|&s| {
                        let part = g.narrow(d as isize, start, s);
                        start += s;
                        Some(part)
                    })
                    .collect()
            },
        )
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
        let (gshape, gp) = (shape.clone(), p.clone());
        Var::from_op_with_graph(
            "pad",
            x.pad(pads, mode),
            &[self],
            move |g| vec![Some(g.pad_backward(&shape, &p, mode))],
            move |g, _| vec![Some(g.pad_backward(&gshape, &gp, mode))],
        )
    }

    /// The adjoint of [`Var::pad`] (its gradient): `self`, of the padded
    /// shape, folded back onto `shape` (the border's values added to the
    /// edge they copy in edge mode, dropped with zeros). The gradient pads.
    pub fn pad_backward(&self, shape: &[usize], pads: &[(usize, usize)], mode: PadMode) -> Var {
        let p = pads.to_vec();
        let gp = p.clone();
        Var::from_op_with_graph(
            "pad_backward",
            self.value().pad_backward(shape, pads, mode),
            &[self],
            move |g| vec![Some(g.pad(&p, mode))],
            move |g, _| vec![Some(g.pad(&gp, mode))],
        )
    }

    /// Reverse the order of the elements along each of `dims`.
    pub fn flip(&self, dims: &[isize]) -> Var {
        let d = dims.to_vec();
        let gd = d.clone();
        Var::from_op_with_graph(
            "flip",
            self.value().flip(dims),
            &[self],
            move |g| vec![Some(g.flip(&d))],
            move |g, _| vec![Some(g.flip(&gd))],
        )
    }

    /// Broadcast to `shape` (NumPy rules); the gradient is summed back.
    pub fn broadcast_to(&self, shape: &[usize]) -> Var {
        let old = self.shape();
        let gold = old.clone();
        Var::from_op_with_graph(
            "broadcast_to",
            self.value().broadcast_to(shape),
            &[self],
            move |g| vec![Some(g.sum_to_shape(&old))],
            move |g, _| vec![Some(g.sum_to_shape(&gold))],
        )
    }
}

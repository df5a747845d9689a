//! Reductions.

use tensor::{BinaryOp, ReduceOp, Tensor};

use crate::Var;

/// The reduced shape with the reduced dims kept as 1, for broadcasting a
/// gradient back over them.
fn keepdim_shape(shape: &[usize], dims: &[isize]) -> Vec<usize> {
    let nd = shape.len() as isize;
    shape
        .iter()
        .enumerate()
        .map(|(i, &s)| {
            let reduced = dims.is_empty()
                || dims
                    .iter()
                    .any(|&d| (if d < 0 { d + nd } else { d }) == i as isize);
            if reduced {
                1
            } else {
                s
            }
        })
        .collect()
}

impl Var {
    /// Sum over `dims` (negative counts from the end; empty means every
    /// dimension), keeping them as size 1 when `keepdim`. The gradient is
    /// broadcast back over the reduced dimensions.
    pub fn sum(&self, dims: &[isize], keepdim: bool) -> Var {
        self.reduce_linear(ReduceOp::Sum, dims, keepdim)
    }

    /// Mean over `dims` (as [`Var::sum`]); the gradient is `g / count`.
    pub fn mean(&self, dims: &[isize], keepdim: bool) -> Var {
        self.reduce_linear(ReduceOp::Mean, dims, keepdim)
    }

    /// Sum of every element: a value of shape `[]` (a loss is reduced to one
    /// with this or [`Var::mean_all`]).
    pub fn sum_all(&self) -> Var {
        self.sum(&[], false)
    }

    /// Mean of every element, of shape `[]`.
    pub fn mean_all(&self) -> Var {
        self.mean(&[], false)
    }

    fn reduce_linear(&self, op: ReduceOp, dims: &[isize], keepdim: bool) -> Var {
        let x = self.value();
        let shape = x.shape().to_vec();
        let kshape = keepdim_shape(&shape, dims);
        let count = shape.iter().product::<usize>() / kshape.iter().product::<usize>().max(1);
        let y = x.reduce(op, dims, keepdim);
        let (gk, gs) = (kshape.clone(), shape.clone());
        let scale = (op == ReduceOp::Mean).then(|| 1.0 / count as f64);
        Var::from_op_with_graph(
            if op == ReduceOp::Sum { "sum" } else { "mean" },
            y,
            &[self],
            move |g| {
                let g = g.reshape(&kshape).broadcast_to(&shape);
                vec![Some(if op == ReduceOp::Mean {
                    g.mul_scalar(1.0 / count as f64)
                } else {
                    g
                })]
            },
            move |g, _| {
                let g = g.reshape(&gk).broadcast_to(&gs);
                vec![Some(match scale {
                    Some(s) => g.mul_scalar(s),
                    None => g,
                })]
            },
        )
    }

    /// Sum down to `shape`, from which `self`'s shape broadcasts (the
    /// gradient of a broadcast operand); the gradient is broadcast back.
    pub fn sum_to_shape(&self, shape: &[usize]) -> Var {
        let old = self.shape();
        let gold = old.clone();
        Var::from_op_with_graph(
            "sum_to_shape",
            self.value().sum_to_shape(shape),
            &[self],
            move |g| vec![Some(g.broadcast_to(&old))],
            move |g, _| vec![Some(g.broadcast_to(&gold))],
        )
    }

    /// Maximum over `dims`; ties share the gradient evenly (as `torch.amax`).
    pub fn max(&self, dims: &[isize], keepdim: bool) -> Var {
        self.reduce_extreme(ReduceOp::Max, dims, keepdim)
    }

    /// Minimum over `dims`; ties share the gradient evenly (as `torch.amin`).
    pub fn min(&self, dims: &[isize], keepdim: bool) -> Var {
        self.reduce_extreme(ReduceOp::Min, dims, keepdim)
    }

    fn reduce_extreme(&self, op: ReduceOp, dims: &[isize], keepdim: bool) -> Var {
        let x = self.value();
        let kshape = keepdim_shape(x.shape(), dims);
        let y = x.reduce(op, dims, keepdim);
        let ys = y.clone();
        let dims = dims.to_vec();
        let (gx, gy, gk, gd) = (x.clone(), ys.clone(), kshape.clone(), dims.clone());
        Var::from_op_with_graph(
            if op == ReduceOp::Max { "max" } else { "min" },
            y,
            &[self],
            move |g| {
                let hit = x.binary(&ys.reshape(&kshape), BinaryOp::Eq);
                let count = hit.sum(&dims, true);
                let share: Tensor = g.reshape(&kshape).div(&count);
                vec![Some(hit.mul(&share))]
            },
            move |g, _| {
                // Which elements are extreme is piecewise constant in x.
                let hit = gx.binary(&gy.reshape(&gk), BinaryOp::Eq);
                let count = Var::constant(hit.sum(&gd, true));
                let share = g.reshape(&gk).div(&count);
                vec![Some(Var::constant(hit).mul(&share))]
            },
        )
    }
}

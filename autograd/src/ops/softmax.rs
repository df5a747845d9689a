//! Softmax and log-softmax along a dimension.

use tensor::Tensor;

use crate::Var;

impl Var {
    /// `exp(xᵢ) / Σⱼ exp(xⱼ)` along `dim` (stable: the maximum is subtracted
    /// first). Its output is saved for backward.
    pub fn softmax(&self, dim: isize) -> Var {
        let y = self.value().softmax(dim);
        let (ys, yg) = (y.clone(), y.clone());
        Var::from_op_with_graph(
            "softmax",
            y,
            &[self],
            move |g| vec![Some(ys.softmax_backward(g, dim))],
            move |g, n| {
                // y ⊙ (g − Σ g ⊙ y)
                let y = n.output(&yg);
                vec![Some(y.mul(&g.sub(&g.mul(&y).sum(&[dim], true))))]
            },
        )
    }

    /// `log softmax(x)` along `dim`, computed directly: finite where the
    /// softmax underflows to 0.
    pub fn log_softmax(&self, dim: isize) -> Var {
        log_softmax_from(self, self.value().log_softmax(dim), dim)
    }
}

/// The recorded log-softmax of `x` along `dim`, given its value `y`: its
/// rules read `y` only.
pub(super) fn log_softmax_from(x: &Var, y: Tensor, dim: isize) -> Var {
    let (ys, yg) = (y.clone(), y.clone());
    Var::from_op_with_graph(
        "log_softmax",
        y,
        &[x],
        move |g| vec![Some(ys.log_softmax_backward(g, dim))],
        move |g, n| {
            // g − softmax(x) ⊙ Σ g
            let p = n.output(&yg).exp();
            vec![Some(g.sub(&p.mul(&g.sum(&[dim], true))))]
        },
    )
}

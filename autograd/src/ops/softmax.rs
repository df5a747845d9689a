//! Softmax and log-softmax along a dimension.

use crate::Var;

impl Var {
    /// `exp(xᵢ) / Σⱼ exp(xⱼ)` along `dim` (stable: the maximum is subtracted
    /// first). Its output is saved for backward.
    pub fn softmax(&self, dim: isize) -> Var {
        let y = self.value().softmax(dim);
        let ys = y.clone();
        Var::from_op("softmax", y, &[self], move |g| {
            vec![Some(ys.softmax_backward(g, dim))]
        })
    }

    /// `log softmax(x)` along `dim`, computed directly: finite where the
    /// softmax underflows to 0.
    pub fn log_softmax(&self, dim: isize) -> Var {
        let y = self.value().log_softmax(dim);
        let ys = y.clone();
        Var::from_op("log_softmax", y, &[self], move |g| {
            vec![Some(ys.log_softmax_backward(g, dim))]
        })
    }
}

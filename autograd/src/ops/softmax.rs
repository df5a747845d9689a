//! Softmax and log-softmax along a dimension.

use crate::Var;

impl Var {
    pub fn softmax(&self, dim: isize) -> Var {
        let y = self.value().softmax(dim);
        let ys = y.clone();
        Var::from_op("softmax", y, &[self], move |g| {
            vec![Some(ys.softmax_backward(g, dim))]
        })
    }

    pub fn log_softmax(&self, dim: isize) -> Var {
        let y = self.value().log_softmax(dim);
        let ys = y.clone();
        Var::from_op("log_softmax", y, &[self], move |g| {
            vec![Some(ys.log_softmax_backward(g, dim))]
        })
    }
}

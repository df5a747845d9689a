//! Matrix products.

use crate::Var;

impl Var {
    /// Matrix product over the last two dimensions, batch dims broadcast.
    pub fn matmul(&self, o: &Var) -> Var {
        let (a, b) = (self.value(), o.value());
        let (ra, rb) = (self.requires_grad(), o.requires_grad());
        Var::from_op("matmul", a.matmul(&b), &[self, o], move |g| {
            // dA = g·Bᵀ, dB = Aᵀ·g, summed over broadcast batch dims.
            vec![
                ra.then(|| g.matmul_t(&b, false, true).sum_to_shape(a.shape())),
                rb.then(|| a.matmul_t(g, true, false).sum_to_shape(b.shape())),
            ]
        })
    }
}

//! Matrix products.

use crate::Var;

impl Var {
    /// Matrix product over the last two dimensions, batch dims broadcast.
    pub fn matmul(&self, o: &Var) -> Var {
        let (a, b) = (self.value(), o.value());
        let (ra, rb) = (self.requires_grad(), o.requires_grad());
        let (sa, sb) = (a.clone(), b.clone());
        Var::from_op_with_graph(
            "matmul",
            a.matmul(&b),
            &[self, o],
            move |g| {
                // dA = g·Bᵀ, dB = Aᵀ·g, summed over broadcast batch dims.
                vec![
                    ra.then(|| g.matmul_t(&b, false, true).sum_to_shape(a.shape())),
                    rb.then(|| a.matmul_t(g, true, false).sum_to_shape(b.shape())),
                ]
            },
            move |g, n| {
                let (av, bv) = (n.input(0, &sa), n.input(1, &sb));
                vec![
                    ra.then(|| g.matmul(&bv.transpose(-2, -1)).sum_to_shape(sa.shape())),
                    rb.then(|| av.transpose(-2, -1).matmul(g).sum_to_shape(sb.shape())),
                ]
            },
        )
    }
}

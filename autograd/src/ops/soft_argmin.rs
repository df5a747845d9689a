//! The fused soft argmin of the disparity head.

use tensor::Tensor;

use crate::{grad_vars, Var};

impl Var {
    /// `Σ_d d·softmax_d(−up(x))` for `x` = `self` (`N×L×H×W`), `up`
    /// interpolating the `L` levels linearly to `levels` disparities
    /// (half-pixel centres): `N×1×H×W`. See `Tensor::depth_soft_argmin`.
    ///
    /// Its graph-building rule differentiates the same function written
    /// in `Var` ops ([`soft_argmin_unfused`]), at the memory of the
    /// `N×levels×H×W` volume the fused kernel avoids.
    pub fn depth_soft_argmin(&self, levels: usize) -> Var {
        let x = self.value();
        let y = x.depth_soft_argmin(levels);
        let gx = x.clone();
        Var::from_op_with_graph(
            "depth_soft_argmin",
            y,
            &[self],
            move |g| vec![Some(x.depth_soft_argmin_backward(g, levels))],
            move |g, n| {
                let x = n.input(0, &gx);
                let y = soft_argmin_unfused(&x, levels);
                grad_vars(&y, g, &[&x], true).unwrap_or_else(|e| panic!("depth_soft_argmin: {e}"))
            },
        )
    }
}

/// [`Var::depth_soft_argmin`] unfused, in `Var` ops: the levels resized
/// along the level axis (a bilinear resize of `N×1×L×HW`, the second axis
/// unchanged), the softmax of the negated costs, the expected level.
pub fn soft_argmin_unfused(x: &Var, levels: usize) -> Var {
    let s = x.shape();
    let (n, l, h, w) = (s[0], s[1], s[2], s[3]);
    let v = x.value();
    let up = x
        .reshape(&[n, 1, l, h * w])
        .resize_bilinear([levels, h * w], false)
        .reshape(&[n, levels, h, w]);
    let d = Tensor::arange(0.0, levels as f64, 1.0, v.dtype())
        .reshape(&[1, levels, 1, 1])
        .to_device(v.device());
    up.neg().softmax(1).mul(&Var::constant(d)).sum(&[1], true)
}

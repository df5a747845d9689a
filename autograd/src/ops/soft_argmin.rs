//! The fused soft argmin of the disparity head.

use crate::Var;

impl Var {
    /// `Σ_d d·softmax_d(−up(x))` for `x` = `self` (`N×L×H×W`), `up`
    /// interpolating the `L` levels linearly to `levels` disparities
    /// (half-pixel centres): `N×1×H×W`. See `Tensor::depth_soft_argmin`.
    pub fn depth_soft_argmin(&self, levels: usize) -> Var {
        let x = self.value();
        let y = x.depth_soft_argmin(levels);
        Var::from_op("depth_soft_argmin", y, &[self], move |g| {
            vec![Some(x.depth_soft_argmin_backward(g, levels))]
        })
    }
}

//! The soft argmin of SPEC §2, composed from primitives.

use autograd::Var;
use tensor::Tensor;

/// Σ_d d·softmax_d(−cost) over dim 1 of an `N×D×H×W` cost: the expected
/// disparity (d = 0..D−1), `N×1×H×W`.
pub fn soft_argmin(cost: &Var) -> Var {
    let c = cost.value();
    let levels = c.dim(1);
    let d = Tensor::arange(0.0, levels as f64, 1.0, c.dtype())
        .reshape(&[1, levels, 1, 1])
        .to_device(c.device());
    cost.neg().softmax(1).mul(&Var::constant(d)).sum(&[1], true)
}

/// The network's disparity from its `N×1×L×h×w` cost: trilinear resize
/// (half-pixel centres) to `maxdisp×H×W`, then the soft argmin, in pixels.
pub fn disparity_from_cost(cost: &Var, maxdisp: usize, size: [usize; 2]) -> Var {
    let s = cost.shape();
    assert!(
        s.len() == 5 && s[1] == 1,
        "disparity_from_cost: expected an N×1×L×h×w cost, got shape {s:?}"
    );
    let up = cost.resize_trilinear([maxdisp, size[0], size[1]], false);
    soft_argmin(&up.squeeze(1))
}

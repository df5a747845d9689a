//! The soft argmin of SPEC §2, composed from primitives.

use autograd::Var;
use tensor::Tensor;

/// Σ_d d·softmax_d(−cost) over dim 1 of an `N×D×H×W` cost: the expected
/// disparity (d = 0..D−1), `N×1×H×W`.
pub fn soft_argmin(cost: &Var) -> Var {
    expected_level(&cost.neg().softmax(1))
}

/// Σ_d d·p_d of `N×D×H×W` probabilities, as the product of the row
/// (0, 1, …, D−1) with each `D×HW` plane: no `N×D×H×W` temporary.
fn expected_level(p: &Var) -> Var {
    let s = p.shape();
    let (n, levels, h, w) = (s[0], s[1], s[2], s[3]);
    let v = p.value();
    let d = Tensor::arange(0.0, levels as f64, 1.0, v.dtype())
        .reshape(&[1, 1, levels])
        .to_device(v.device());
    Var::constant(d)
        .matmul(&p.reshape(&[n, levels, h * w]))
        .reshape(&[n, 1, h, w])
}

/// The network's disparity from its `N×1×L×h×w` cost: trilinear resize
/// (half-pixel centres) to `maxdisp×H×W`, then the soft argmin, in pixels.
///
/// The resize is separable: a bilinear resize of the `L` levels to `H×W`,
/// then the level axis, which the fused `depth_soft_argmin` interpolates
/// per pixel on the fly: the `N×maxdisp×H×W` volume never exists.
pub fn disparity_from_cost(cost: &Var, maxdisp: usize, size: [usize; 2]) -> Var {
    let s = cost.shape();
    assert!(
        s.len() == 5 && s[1] == 1,
        "disparity_from_cost: expected an N×1×L×h×w cost, got shape {s:?}"
    );
    cost.squeeze(1)
        .resize_bilinear(size, false)
        .depth_soft_argmin(maxdisp)
}

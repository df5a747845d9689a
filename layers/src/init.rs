//! PyTorch's default initialisation of convolutions, from a seeded generator.
//!
//! `kaiming_uniform_(w, a=√5)` draws U(−b, b) with
//! b = gain·√(3 / fan_in), gain = √(2 / (1 + a²)) = √(1/3), so b = 1/√fan_in;
//! the bias draws U(−1/√fan_in, 1/√fan_in) with the same fan_in.
//! `_calculate_fan_in_and_fan_out` takes fan_in = size(1) · ∏kernel, which is
//! `in` for a convolution (`out × in × k…`) and `out` for a transposed one
//! (`in × out × k…`).

use tensor::{DType, Rng, Tensor};

/// fan_in of a weight laid out `a × b × k…`: b · ∏k (PyTorch's rule).
pub fn fan_in(weight_shape: &[usize]) -> usize {
    assert!(
        weight_shape.len() >= 2,
        "fan_in: weight of shape {weight_shape:?} has fewer than two dims"
    );
    weight_shape[1] * weight_shape[2..].iter().product::<usize>()
}

/// The bound 1/√fan_in of both the weight and the bias draws.
pub fn conv_bound(weight_shape: &[usize]) -> f64 {
    let fan = fan_in(weight_shape);
    if fan == 0 {
        0.0
    } else {
        1.0 / (fan as f64).sqrt()
    }
}

/// A convolution's weight and optional bias (`bias_len` values), drawn in
/// that order as PyTorch does.
pub fn conv_params(
    weight_shape: &[usize],
    bias_len: Option<usize>,
    dtype: DType,
    rng: &mut Rng,
) -> (Tensor, Option<Tensor>) {
    let b = conv_bound(weight_shape);
    let w = Tensor::rand_uniform(weight_shape, -b, b, dtype, rng);
    let bias = bias_len.map(|n| Tensor::rand_uniform(&[n], -b, b, dtype, rng));
    (w, bias)
}

//! The op families `audit op NAME` checks: each with its inputs' default
//! shapes, the values its inputs are drawn from (away from kinks and off
//! the domain's edge), and the function of them that is gradchecked.

use autograd::Var;
use tensor::{DType, PadMode, Rng, Tensor, View};

/// Where an input's values are drawn from.
#[derive(Clone, Copy)]
pub enum Values {
    /// Standard normal.
    Normal,
    /// Normal, moved 0.1 away from 0 (the kink of abs and leaky ReLU).
    AwayFromZero,
    /// Uniform in [lo, hi).
    Uniform(f64, f64),
    /// Disparities: uniform in [0.3, 2.7) and at least 0.1 from a whole
    /// pixel, where the warp's bilinear weights switch.
    Disparity,
}

/// One op family.
pub struct Op {
    pub name: &'static str,
    /// What is checked, for `--help`.
    pub what: &'static str,
    /// What each input is (`image`, `disparity`, `weight`, …): the
    /// report's name of the input.
    pub inputs: &'static [&'static str],
    pub shapes: &'static [&'static [usize]],
    pub values: &'static [Values],
    pub f: fn(&[Var]) -> Var,
}

/// Labels 0..classes for a cross-entropy over `N×C×…` logits (constant:
/// they take no gradient).
fn labels_for(logits: &Var) -> Tensor {
    let s = logits.shape();
    let mut shape = s.clone();
    let classes = shape.remove(1);
    let n: usize = shape.iter().product();
    let v: Vec<f64> = (0..n).map(|i| ((i * 7) % classes) as f64).collect();
    Tensor::from_vec(v, &shape)
}

#[rustfmt::skip]
pub const OPS: &[Op] = &[
    Op { name: "add", what: "x + y (broadcasting)", inputs: &["x", "y"], shapes: &[&[2, 3, 4], &[4]], values: &[Values::Normal, Values::Normal], f: |v| v[0].add(&v[1]) },
    Op { name: "sub", what: "x − y (broadcasting)", inputs: &["x", "y"], shapes: &[&[2, 3, 4], &[3, 1]], values: &[Values::Normal, Values::Normal], f: |v| v[0].sub(&v[1]) },
    Op { name: "mul", what: "x · y (broadcasting)", inputs: &["x", "y"], shapes: &[&[2, 3, 4], &[4]], values: &[Values::Normal, Values::Normal], f: |v| v[0].mul(&v[1]) },
    Op { name: "div", what: "x / y, y in [0.5, 2)", inputs: &["x", "y"], shapes: &[&[2, 3, 4], &[4]], values: &[Values::Normal, Values::Uniform(0.5, 2.0)], f: |v| v[0].div(&v[1]) },
    Op { name: "maximum", what: "max(x, y)", inputs: &["x", "y"], shapes: &[&[3, 4], &[3, 4]], values: &[Values::Normal, Values::Normal], f: |v| v[0].maximum(&v[1]) },
    Op { name: "minimum", what: "min(x, y)", inputs: &["x", "y"], shapes: &[&[3, 4], &[3, 4]], values: &[Values::Normal, Values::Normal], f: |v| v[0].minimum(&v[1]) },
    Op { name: "neg", what: "−x", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Normal], f: |v| v[0].neg() },
    Op { name: "exp", what: "exp x", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Normal], f: |v| v[0].exp() },
    Op { name: "log", what: "log x, x in [0.2, 3)", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Uniform(0.2, 3.0)], f: |v| v[0].log() },
    Op { name: "abs", what: "|x|, x away from 0", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::AwayFromZero], f: |v| v[0].abs() },
    Op { name: "sqrt", what: "√x, x in [0.2, 3)", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Uniform(0.2, 3.0)], f: |v| v[0].sqrt() },
    Op { name: "square", what: "x²", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Normal], f: |v| v[0].square() },
    Op { name: "powf", what: "x^1.7, x in [0.2, 3)", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Uniform(0.2, 3.0)], f: |v| v[0].powf(1.7) },
    Op { name: "clamp", what: "clamp(x, −0.5, 0.5)", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Uniform(-1.0, 1.0)], f: |v| v[0].clamp(-0.5, 0.5) },
    Op { name: "affine", what: "1.5·x − 0.25", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::Normal], f: |v| v[0].affine(1.5, -0.25) },
    Op { name: "leaky_relu", what: "leaky ReLU, slope 0.1", inputs: &["x"], shapes: &[&[3, 4]], values: &[Values::AwayFromZero], f: |v| v[0].leaky_relu(0.1) },
    Op { name: "sum", what: "sum over axis 1", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| v[0].sum(&[1], false) },
    Op { name: "mean", what: "mean over axis 1", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| v[0].mean(&[1], true) },
    Op { name: "max", what: "max over axis 1", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| v[0].max(&[1], false) },
    Op { name: "min", what: "min over axis 1", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| v[0].min(&[1], false) },
    Op { name: "sum_all", what: "sum of every element", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| v[0].sum_all() },
    Op { name: "mean_all", what: "mean of every element", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| v[0].mean_all() },
    Op { name: "softmax", what: "softmax over axis 1 (times a fixed ramp, so its sum is not constant)", inputs: &["x"], shapes: &[&[2, 5, 3]], values: &[Values::Normal], f: |v| ramp(&v[0].softmax(1)) },
    Op { name: "log_softmax", what: "log-softmax over axis 1", inputs: &["x"], shapes: &[&[2, 5, 3]], values: &[Values::Normal], f: |v| v[0].log_softmax(1) },
    Op { name: "cross_entropy", what: "cross-entropy of N×C×… logits, fixed labels", inputs: &["logits"], shapes: &[&[2, 5, 3, 4]], values: &[Values::Normal], f: |v| v[0].cross_entropy(&labels_for(&v[0]), 255) },
    Op { name: "matmul", what: "x @ y (batched where 3-D)", inputs: &["x", "y"], shapes: &[&[3, 4], &[4, 5]], values: &[Values::Normal, Values::Normal], f: |v| v[0].matmul(&v[1]) },
    Op { name: "conv2d", what: "2-D convolution x ⋆ w + b, stride 1, padding 1", inputs: &["image", "weight", "bias"], shapes: &[&[1, 2, 5, 6], &[3, 2, 3, 3], &[3]], values: &[Values::Normal, Values::Normal, Values::Normal], f: |v| v[0].conv2d(&v[1], Some(&v[2]), [1, 1], [1, 1], [1, 1]) },
    Op { name: "conv2d_strided", what: "2-D convolution, stride 2, padding 2, dilation 2, no bias", inputs: &["image", "weight"], shapes: &[&[1, 2, 7, 8], &[3, 2, 3, 3]], values: &[Values::Normal, Values::Normal], f: |v| v[0].conv2d(&v[1], None, [2, 2], [2, 2], [2, 2]) },
    Op { name: "conv3d", what: "3-D convolution, stride 1, padding 1", inputs: &["volume", "weight", "bias"], shapes: &[&[1, 2, 3, 4, 4], &[2, 2, 3, 3, 3], &[2]], values: &[Values::Normal, Values::Normal, Values::Normal], f: |v| v[0].conv3d(&v[1], Some(&v[2]), [1; 3], [1; 3], [1; 3]) },
    Op { name: "conv_transpose3d", what: "3-D transposed convolution, stride 2, padding 1, output padding 1", inputs: &["volume", "weight", "bias"], shapes: &[&[1, 2, 2, 3, 3], &[2, 2, 3, 3, 3], &[2]], values: &[Values::Normal, Values::Normal, Values::Normal], f: |v| v[0].conv_transpose3d(&v[1], Some(&v[2]), [2; 3], [1; 3], [1; 3]) },
    Op { name: "batch_norm", what: "batch norm by the batch's statistics, weight and bias", inputs: &["x", "weight", "bias"], shapes: &[&[3, 2, 3, 3], &[2], &[2]], values: &[Values::Normal, Values::Normal, Values::Normal], f: |v| v[0].batch_norm_training(&v[1], &v[2], 1e-5).0 },
    Op { name: "max_pool2d", what: "3×3 max pooling, stride 2, padding 1", inputs: &["image"], shapes: &[&[1, 2, 6, 6]], values: &[Values::Normal], f: |v| v[0].max_pool2d([3, 3], [2, 2], [1, 1]) },
    Op { name: "avg_pool2d", what: "3×3 average pooling, stride 2, padding 1, ceil mode", inputs: &["image"], shapes: &[&[1, 2, 6, 7]], values: &[Values::Normal], f: |v| v[0].avg_pool2d([3, 3], [2, 2], [1, 1], true) },
    Op { name: "resize_bilinear", what: "bilinear resize to 7×9 (half-pixel centres)", inputs: &["image"], shapes: &[&[1, 2, 4, 5]], values: &[Values::Normal], f: |v| v[0].resize_bilinear([7, 9], false) },
    Op { name: "resize_trilinear", what: "trilinear resize to 5×6×7 (corners aligned)", inputs: &["volume"], shapes: &[&[1, 1, 3, 4, 4]], values: &[Values::Normal], f: |v| v[0].resize_trilinear([5, 6, 7], true) },
    Op { name: "reshape", what: "reshape to (first axis, rest)", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| ramp(&v[0].reshape_infer(&[v[0].shape()[0] as isize, -1])) },
    Op { name: "permute", what: "reverse the axes", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| ramp(&v[0].permute(&(0..v[0].shape().len()).rev().collect::<Vec<_>>())) },
    Op { name: "narrow", what: "elements 1.. of the last axis", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| { let n = v[0].shape().last().copied().unwrap_or(1); v[0].narrow(-1, 1, n.saturating_sub(1)) } },
    Op { name: "cat", what: "concatenate along axis 0", inputs: &["x", "y"], shapes: &[&[2, 3], &[1, 3]], values: &[Values::Normal, Values::Normal], f: |v| ramp(&Var::cat(&v.iter().collect::<Vec<_>>(), 0)) },
    Op { name: "pad", what: "edge padding of the last two axes by (1, 2)", inputs: &["image"], shapes: &[&[1, 2, 3, 4]], values: &[Values::Normal], f: |v| { let n = v[0].shape().len(); let pads: Vec<(usize, usize)> = (0..n).map(|d| if d + 2 >= n { (1, 2) } else { (0, 0) }).collect(); v[0].pad(&pads, PadMode::Replicate) } },
    Op { name: "flip", what: "flip the last axis", inputs: &["x"], shapes: &[&[2, 3, 4]], values: &[Values::Normal], f: |v| ramp(&v[0].flip(&[-1])) },
    Op { name: "broadcast_to", what: "broadcast to 2 × the shape", inputs: &["x"], shapes: &[&[3, 1]], values: &[Values::Normal], f: |v| { let mut s = vec![2]; s.extend(v[0].shape().iter().map(|&d| if d == 1 { 3 } else { d })); ramp(&v[0].broadcast_to(&s)) } },
    Op { name: "warp", what: "warp an N×C×H×W image by an N×1×H×W disparity (sign −1)", inputs: &["image", "disparity"], shapes: &[&[1, 2, 4, 6], &[1, 1, 4, 6]], values: &[Values::Normal, Values::Disparity], f: |v| v[0].warp(&v[1], -1.0) },
    Op { name: "cost_volume", what: "left-view cost volume of N×F×H×W features, 3 levels", inputs: &["left features", "right features"], shapes: &[&[1, 2, 3, 6], &[1, 2, 3, 6]], values: &[Values::Normal, Values::Normal], f: |v| v[0].cost_volume(&v[1], 3, View::Left) },
    Op { name: "depth_soft_argmin", what: "soft argmin of an N×L×H×W cost over 6 disparities", inputs: &["cost"], shapes: &[&[1, 3, 2, 4]], values: &[Values::Normal], f: |v| v[0].depth_soft_argmin(6) },
];

/// `x` times a fixed ramp 1, 2, 3, … over its elements: for ops whose
/// plain sum over some axis is constant (a check by projection would
/// otherwise not see every output).
fn ramp(x: &Var) -> Var {
    let s = x.shape();
    let n: usize = s.iter().product();
    let r: Vec<f64> = (1..=n).map(|i| i as f64).collect();
    let r = Tensor::from_vec(r, &s).to_dtype(x.value().dtype());
    x.mul(&Var::constant(r))
}

/// The op of this name.
pub fn find(name: &str) -> Option<&'static Op> {
    OPS.iter().find(|o| o.name == name)
}

/// Every op's name, and what it checks: for `--help`.
pub fn listing() -> String {
    let mut s = String::from("Op families (audit op NAME):\n");
    for op in OPS {
        let shapes: Vec<String> = op.shapes.iter().map(|s| shape_text(s)).collect();
        s += &format!("  {:<18} {} [{}]\n", op.name, op.what, shapes.join(", "));
    }
    s
}

pub fn shape_text(s: &[usize]) -> String {
    if s.is_empty() {
        "scalar".into()
    } else {
        s.iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join("x")
    }
}

/// An input of `shape` with values as `values` says, in float64.
pub fn draw(shape: &[usize], values: Values, rng: &mut Rng) -> Tensor {
    match values {
        Values::Normal => Tensor::randn(shape, 0.0, 1.0, DType::F64, rng),
        Values::AwayFromZero => {
            let v: Vec<f64> = Tensor::randn(shape, 0.0, 1.0, DType::F64, rng)
                .to_vec_f64()
                .into_iter()
                .map(|x| x + 0.1 * x.signum())
                .collect();
            Tensor::from_vec(v, shape)
        }
        Values::Uniform(lo, hi) => Tensor::rand_uniform(shape, lo, hi, DType::F64, rng),
        Values::Disparity => {
            let v: Vec<f64> = Tensor::rand_uniform(shape, 0.3, 2.7, DType::F64, rng)
                .to_vec_f64()
                .into_iter()
                .map(|d| {
                    let frac = d - d.floor();
                    d.floor() + frac.clamp(0.1, 0.9)
                })
                .collect();
            Tensor::from_vec(v, shape)
        }
    }
}

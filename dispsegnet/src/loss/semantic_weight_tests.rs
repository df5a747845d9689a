//! L_s's semantic weight on a hand-made case (SPEC §4): an edge in the
//! embedding lowers the weight of the disparity's curvature there, and
//! only there.

use autograd::Var;
use tensor::Tensor;

use super::smoothness;

const H: usize = 32;
const W: usize = 64;

/// A `1×1×H×W` disparity, 0 but for a column of 1 at `x`: its second
/// difference along x is 1, −2, 1 at the interior positions x − 2, x − 1,
/// x, and 0 along y.
fn ridge(x: usize) -> Var {
    let mut d = vec![0.0f64; H * W];
    for row in d.chunks_exact_mut(W) {
        row[x] = 1.0;
    }
    Var::constant(Tensor::from_vec(d, &[1, 1, H, W]))
}

/// A `1×2×H/8×W/8` embedding: channel 0 steps from 0 to `step` between
/// the low-resolution columns 3 and 4, channel 1 is 0.
fn embedding(step: f64) -> Var {
    let (h, w) = (H / 8, W / 8);
    let mut e = vec![0.0f64; 2 * h * w];
    for (i, v) in e[..h * w].iter_mut().enumerate() {
        if i % w >= 4 {
            *v = step;
        }
    }
    Var::constant(Tensor::from_vec(e, &[1, 2, h, w]))
}

/// L_s with the left-right weight at 0, so only the semantic weight S_x
/// multiplies |∂²x D|: Σ S_x·|∂²x D| / (H·(W − 2)).
fn semantic_only(disp: &Var, e: &Var) -> f64 {
    let no_lr = Tensor::zeros(&[1, 1, H, W], tensor::DType::F64);
    smoothness(disp, &no_lr, e).value().to_vec_f64()[0]
}

#[test]
fn an_edge_in_the_embedding_lowers_the_semantic_weight_there() {
    // Low resolution: |∂²x e| averaged over the 2 channels is 0.5 at the
    // columns 3 and 4 beside the step, so S = exp(−0.5) there and 1 at the
    // other interior columns. Resized (half-pixel centres) from 6 to 62
    // columns, S is exp(−0.5) on the full-resolution interior columns 26
    // to 35 (between the two lowered samples) and 1 up to column 6.
    let e = embedding(1.0);
    // The ridge's curvature (1 + 2 + 1 per row) falls on interior columns
    // 29–31 (at the edge) or 3–5 (far from it).
    let at_edge = semantic_only(&ridge(31), &e);
    let far = semantic_only(&ridge(5), &e);
    let per_row = 4.0 / (H * (W - 2)) as f64 * H as f64;
    assert!(
        (far - per_row).abs() < 1e-12,
        "far from the edge: S = 1, L_s {far}"
    );
    assert!(
        (at_edge / far - (-0.5f64).exp()).abs() < 1e-9,
        "at the edge the weight is exp(−0.5) = 0.607 of the flat one: {at_edge} / {far}"
    );
    // A stronger edge lowers it more; no edge leaves it at 1.
    let strong = semantic_only(&ridge(31), &embedding(4.0));
    assert!((strong / far - (-2.0f64).exp()).abs() < 1e-9, "{strong}");
    let flat = semantic_only(&ridge(31), &embedding(0.0));
    assert!((flat - far).abs() < 1e-12, "{flat}");
}

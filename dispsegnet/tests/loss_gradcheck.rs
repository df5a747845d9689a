//! Float64 gradchecks of each loss term of SPEC §4 on its own (full
//! Jacobian, PyTorch's tolerances), with respect to everything it
//! differentiates: the photometric and consistency terms through the warp
//! into the disparity, the regularisation, the smoothness with its
//! semantic weight at 1/8 (revision 2), and both parts of the segmentation
//! loss (the right part through the warp of the logits).

use autograd::{gradcheck, GradcheckOptions, Var};
use dispsegnet::loss::{consistency, photometric, regularisation, segmentation, smoothness};
use tensor::{DType, Rng, Tensor};

const H: usize = 6;
const W: usize = 10;

fn rand(shape: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, lo, hi, DType::F64, &mut Rng::new(seed))
}

fn image(seed: u64) -> Tensor {
    rand(&[1, 3, H, W], -1.0, 1.0, seed)
}

/// Disparities away from integers, so the warp's bilinear weights do not
/// switch pixels within the finite-difference step.
fn disparity(seed: u64) -> Tensor {
    rand(&[1, 1, H, W], 0.3, 2.7, seed)
}

#[track_caller]
fn check(name: &str, f: impl Fn(&[Var]) -> Var, inputs: &[Tensor]) {
    if let Err(e) = gradcheck(f, inputs, &GradcheckOptions::default()) {
        panic!("{name}: {e}");
    }
}

#[test]
fn photometric_through_the_warp() {
    let (left, right) = (image(1), image(2));
    check(
        "photometric",
        |v| photometric(&Var::constant(left.clone()), &v[0].warp(&v[1], -1.0)),
        &[right, disparity(3)],
    );
}

#[test]
fn consistency_through_both_warps() {
    let left = image(4);
    check(
        "consistency",
        |v| {
            let there = Var::constant(left.clone()).warp(&v[1], 1.0);
            consistency(&Var::constant(left.clone()), &there.warp(&v[0], -1.0))
        },
        &[disparity(5), disparity(6)],
    );
}

#[test]
fn regularisation_of_the_disparity() {
    let img = image(7);
    check(
        "regularisation",
        |v| regularisation(&v[0], &Var::constant(img.clone())),
        &[disparity(8)],
    );
}

#[test]
fn smoothness_into_the_disparity_and_the_embedding_at_one_eighth() {
    let lr_weight = rand(&[1, 1, H, W], 0.05, 1.0, 9);
    check(
        "smoothness",
        |v| smoothness(&v[0], &lr_weight, &v[1]),
        &[disparity(10), rand(&[1, 4, 3, 5], -1.0, 1.0, 11)],
    );
}

#[test]
fn segmentation_both_parts() {
    let labels: Vec<f64> = (0..H * W)
        .map(|i| if i % 7 == 3 { 255.0 } else { (i % 19) as f64 })
        .collect();
    let labels = Tensor::from_vec(labels, &[1, H, W]);
    let inputs = [
        rand(&[1, 19, H, W], -2.0, 2.0, 12),
        rand(&[1, 19, H, W], -2.0, 2.0, 13),
        disparity(14),
    ];
    check(
        "segmentation (left logits)",
        |v| segmentation(&v[0], &v[1], &v[2], &labels).0,
        &inputs,
    );
    check(
        "segmentation (right logits warped)",
        |v| segmentation(&v[0], &v[1], &v[2], &labels).1,
        &inputs,
    );
}

//! The loss terms of SPEC §4 (revision 2), one part (one view) each.
//! `image` arguments are `N×3×H×W` in [−1, 1], disparities `N×1×H×W`, the
//! embedding `N×E×h×w` at its own resolution (1/8).

use autograd::Var;
use tensor::{Tensor, View};

use super::diff::{diff1, diff2, interior, Axis};
use super::ssim::ssim_dist;
use crate::metrics::IGNORE_LABEL;

/// The cap t of the smoothness term's left-right difference.
pub const SMOOTHNESS_CAP: f64 = 3.0;

fn l1(a: &Var, b: &Var) -> Var {
    a.sub(b).abs().mean_all()
}

/// L_p for one view: 0.85·mean(SSIM_d(I, I')) + 0.15·mean|I − I'| +
/// 0.15·(mean|∂x I − ∂x I'| + mean|∂y I − ∂y I'|), SSIM on both images
/// mapped back to [0, 1], the range its constants assume.
pub fn photometric(image: &Var, reconstructed: &Var) -> Var {
    let unit = |v: &Var| v.affine(0.5, 0.5);
    let ssim = ssim_dist(&unit(image), &unit(reconstructed)).mean_all();
    let grads = l1(&diff1(image, Axis::X), &diff1(reconstructed, Axis::X))
        .add(&l1(&diff1(image, Axis::Y), &diff1(reconstructed, Axis::Y)));
    ssim.mul_scalar(0.85)
        .add(&l1(image, reconstructed).mul_scalar(0.15))
        .add(&grads.mul_scalar(0.15))
}

/// L_c for one view: mean|I − I''|, I'' the image warped there and back.
pub fn consistency(image: &Var, reconstructed_twice: &Var) -> Var {
    l1(image, reconstructed_twice)
}

/// exp(−mean_c|∂² g|) along an axis: the edge-aware weight of a guide map.
fn edge_weight(guide: &Var, axis: Axis) -> Var {
    diff2(guide, axis).abs().mean(&[1], true).neg().exp()
}

/// L_r for one view: mean(|∂²x D|·exp(−mean_c|∂²x I|)) + the same in y.
pub fn regularisation(disp: &Var, image: &Var) -> Var {
    [Axis::X, Axis::Y]
        .iter()
        .map(|&a| diff2(disp, a).abs().mul(&edge_weight(image, a)).mean_all())
        .reduce(|a, b| a.add(&b))
        .expect("two axes")
}

/// The left-right weight of L_s, a constant (no gradient flows through
/// it): exp(min(|D − D'|, t) − t), D' the other view's disparity warped
/// into this one.
pub fn smoothness_weight(disp: &Var, disp_seen: &Var) -> Tensor {
    let t = SMOOTHNESS_CAP;
    disp.value()
        .sub(&disp_seen.value())
        .abs()
        .clamp(0.0, t)
        .add_scalar(-t)
        .exp()
}

/// L_s for one view: mean(|∂²x D|·(S_x + W)) + the same in y, W the
/// left-right weight of [`smoothness_weight`] (at the interior positions)
/// and S_x the semantic weight exp(−mean_c|∂²x e|), computed on the
/// embedding e at its own resolution and resized bilinearly (half-pixel
/// centres) to the interior positions of D. Second differences of an
/// upsampled map vanish between its grid lines, so the weight is taken
/// before the resize (SPEC §4, revision 2).
pub fn smoothness(disp: &Var, lr_weight: &Tensor, embedding_lo: &Var) -> Var {
    let lr_weight = Var::constant(lr_weight.clone());
    [Axis::X, Axis::Y]
        .iter()
        .map(|&a| {
            let d2 = diff2(disp, a);
            let s = d2.shape();
            let semantic = edge_weight(embedding_lo, a).resize_bilinear([s[2], s[3]], false);
            let w = semantic.add(&interior(&lr_weight, a));
            d2.abs().mul(&w).mean_all()
        })
        .reduce(|a, b| a.add(&b))
        .expect("two axes")
}

/// The two parts of L_seg: CE(logits_L, labels) and
/// CE(warp(logits_R, D_L, −1), labels), label 255 ignored.
pub fn segmentation(
    logits_left: &Var,
    logits_right: &Var,
    disp_left: &Var,
    labels: &Tensor,
) -> (Var, Var) {
    let part = |v| segmentation_part(v, logits_left, logits_right, disp_left, labels);
    (part(View::Left), part(View::Right))
}

/// One part of L_seg: that of the left logits or of the right ones warped
/// into the left view.
pub(super) fn segmentation_part(
    view: View,
    logits_left: &Var,
    logits_right: &Var,
    disp_left: &Var,
    labels: &Tensor,
) -> Var {
    let logits = match view {
        View::Left => logits_left.clone(),
        View::Right => logits_right.warp(disp_left, -1.0),
    };
    logits.cross_entropy(labels, IGNORE_LABEL)
}

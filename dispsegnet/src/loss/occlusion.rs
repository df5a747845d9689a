//! An occlusion-aware photometric loss (an option beyond the SPEC,
//! `train --occlusion-mask`): L_p of SPEC §4 over the pixels that can be
//! matched only. A pixel leaves the loss where its match falls outside the
//! other view (the left border of the left image, the right border of the
//! right one: no reconstruction exists there) or where it fails a
//! left-right check (|D − D'| > threshold, D' the other view's disparity
//! seen through D: an occlusion, or a wrong match), as Monodepth2's masks
//! leave out pixels that cannot be explained by the other view. The mask
//! is a constant (no gradient flows through it), recomputed at every step
//! from the current disparities.
//!
//! It enters training as a [`LossTerm`] like any term of one's own: a
//! run with `TrainConfig::occlusion_mask` trains the terms
//! [`OccludedPhotometric::standing_for`] its photometric ones, at the
//! same weights, instead of those.

use autograd::{no_grad, Var};
use tensor::{Tensor, View};

use super::diff::{diff1, Axis};
use super::ssim::ssim_dist;
use super::term::{Loss, LossCache, LossTerm};
use super::{view_name, LossInputs, LossSet, Stage, TableTerm};
use crate::model::Outputs;
use crate::train::WeightConfig;
use crate::Error;

/// The default threshold of the left-right check, in pixels (the SPEC's
/// post-processing uses 1; a little more tolerance keeps the pixels of a
/// disparity that is still coarse early in training).
pub const OCCLUSION_LR_THRESHOLD: f64 = 2.0;

/// 1 where the pixel's match `x + sign·D(x)` lies inside the other view
/// (`0 ≤ x + sign·D ≤ W − 1`) and `|D − warp(D_other, D, sign)| ≤
/// threshold`; 0 elsewhere. `disp`, `disp_other`: `N×1×H×W`; `sign` −1
/// for the left view, +1 for the right, as the photometric warp.
pub fn occlusion_mask(disp: &Tensor, disp_other: &Tensor, sign: f64, threshold: f64) -> Tensor {
    let s = disp.shape().to_vec();
    assert!(
        s.len() == 4 && s[1] == 1 && disp_other.shape() == s.as_slice(),
        "occlusion_mask: disparities of shapes {:?} and {:?} (expected N×1×H×W both)",
        s,
        disp_other.shape()
    );
    let w = s[3];
    let seen = no_grad(|| {
        Var::constant(disp_other.clone())
            .warp(&Var::constant(disp.clone()), sign)
            .value()
    });
    let ok: Vec<f64> = disp
        .to_vec_f64()
        .iter()
        .zip(seen.to_vec_f64())
        .enumerate()
        .map(|(i, (&d, o))| {
            let x = (i % w) as f64 + sign * d;
            let inside = (0.0..=(w - 1) as f64).contains(&x);
            f64::from(inside && (d - o).abs() <= threshold)
        })
        .collect();
    Tensor::from_vec(ok, &s)
        .to_dtype(disp.dtype())
        .to_device(disp.device())
}

/// Σ map·mask / Σ mask over a map and a mask of the same shape (0 where
/// the mask is empty).
fn masked_mean(map: &Var, mask: &Tensor) -> Var {
    let count = mask.sum_all().item().max(1.0);
    map.mul(&Var::constant(mask.clone()))
        .sum_all()
        .mul_scalar(1.0 / count)
}

/// `mask` (`N×1×H×W`) cut to `h × w` from offset (`y0`, `x0`) and
/// repeated over `c` channels.
fn window(mask: &Tensor, c: usize, y0: usize, x0: usize, h: usize, w: usize) -> Tensor {
    let m = mask.narrow(2, y0, h).narrow(3, x0, w);
    let planes: Vec<Tensor> = (0..c).map(|_| m.clone()).collect();
    let refs: Vec<&Tensor> = planes.iter().collect();
    Tensor::cat(&refs, 1)
}

/// L_p of SPEC §4 over the pixels where `mask` (`N×1×H×W`, 1 = kept) is
/// 1: 0.85·SSIM_d + 0.15·|I − I'| + 0.15·(|∂x I − ∂x I'| + |∂y I − ∂y I'|),
/// each a mean over the kept positions of its map (an SSIM window or a
/// difference is kept where all its pixels are). With a mask of ones it is
/// [`super::photometric`].
pub fn masked_photometric(image: &Var, reconstructed: &Var, mask: &Tensor) -> Var {
    let s = image.shape();
    let (c, h, w) = (s[1], s[2], s[3]);
    let unit = |v: &Var| v.affine(0.5, 0.5);
    // A 3×3 window is kept where all its nine pixels are.
    let full = no_grad(|| {
        Var::constant(mask.clone())
            .avg_pool2d([3, 3], [1, 1], [0, 0], false)
            .value()
    });
    let kept: Vec<f64> = full
        .to_vec_f64()
        .iter()
        .map(|&v| f64::from(v > 1.0 - 1e-6))
        .collect();
    let kept = Tensor::from_vec(kept, full.shape())
        .to_dtype(mask.dtype())
        .to_device(mask.device());
    let ssim_mask = window(&kept, c, 0, 0, h - 2, w - 2);
    let ssim = masked_mean(&ssim_dist(&unit(image), &unit(reconstructed)), &ssim_mask);
    let l1 = masked_mean(
        &image.sub(reconstructed).abs(),
        &window(mask, c, 0, 0, h, w),
    );
    let gx_mask = window(mask, c, 0, 0, h, w - 1).mul(&window(mask, c, 0, 1, h, w - 1));
    let gy_mask = window(mask, c, 0, 0, h - 1, w).mul(&window(mask, c, 1, 0, h - 1, w));
    let gx = masked_mean(
        &diff1(image, Axis::X)
            .sub(&diff1(reconstructed, Axis::X))
            .abs(),
        &gx_mask,
    );
    let gy = masked_mean(
        &diff1(image, Axis::Y)
            .sub(&diff1(reconstructed, Axis::Y))
            .abs(),
        &gy_mask,
    );
    ssim.mul_scalar(0.85)
        .add(&l1.mul_scalar(0.15))
        .add(&gx.add(&gy).mul_scalar(0.15))
}

/// One view's occlusion-aware photometric term of one stage, named
/// `<stage>.occluded_photometric.<view>`: [`masked_photometric`] of the
/// view against the other view warped into it, under [`occlusion_mask`]
/// at [`OCCLUSION_LR_THRESHOLD`] (a constant of the [`LossCache`]).
pub struct OccludedPhotometric {
    name: String,
    stage: Stage,
    view: View,
}

impl OccludedPhotometric {
    /// The term of `stage` and `view`.
    pub fn new(stage: Stage, view: View) -> OccludedPhotometric {
        OccludedPhotometric {
            name: format!("{}.occluded_photometric.{}", stage.name(), view_name(view)),
            stage,
            view,
        }
    }

    /// The occlusion-aware terms that stand for the photometric terms of
    /// `losses` (`init.p`, `ref.p`), both views of each, at the weights
    /// `weights` gives those (`train --occlusion-mask`).
    pub fn standing_for(losses: &LossSet, weights: &WeightConfig) -> Result<Loss, Error> {
        let mut terms = Loss::default();
        for (table, stage) in PHOTOMETRIC {
            if losses.contains(table) {
                for view in [View::Left, View::Right] {
                    terms = terms.with(OccludedPhotometric::new(stage, view), weights.of(table))?;
                }
            }
        }
        Ok(terms)
    }

    /// The photometric table term (`init.p` or `ref.p`) that the term of
    /// this name stands for, if it is one of these terms.
    pub fn stands_for(name: &str) -> Option<TableTerm> {
        PHOTOMETRIC.into_iter().find_map(|(table, stage)| {
            [View::Left, View::Right]
                .into_iter()
                .any(|view| OccludedPhotometric::new(stage, view).name == name)
                .then_some(table)
        })
    }
}

/// The photometric table terms, each with its stage.
const PHOTOMETRIC: [(TableTerm, Stage); 2] = [
    (TableTerm::InitPhotometric, Stage::Init),
    (TableTerm::RefPhotometric, Stage::Refined),
];

impl LossTerm for OccludedPhotometric {
    fn name(&self) -> &str {
        &self.name
    }

    fn compute(&self, outputs: &Outputs, batch: &LossInputs, cache: &mut LossCache) -> Var {
        let disp = |v: View| match self.stage {
            Stage::Init => &outputs.view(v).disp_init,
            Stage::Refined => &outputs.view(v).disp,
        };
        let (other, sign, image, other_image) = match self.view {
            View::Left => (View::Right, -1.0, &batch.left, &batch.right),
            View::Right => (View::Left, 1.0, &batch.right, &batch.left),
        };
        let (d, d_other) = (disp(self.view), disp(other));
        let mask = cache.constant(&format!("{}.mask", self.name), || {
            occlusion_mask(&d.value(), &d_other.value(), sign, OCCLUSION_LR_THRESHOLD)
        });
        let reconstructed = Var::constant(other_image.clone()).warp(d, sign);
        masked_photometric(&Var::constant(image.clone()), &reconstructed, &mask)
    }
}

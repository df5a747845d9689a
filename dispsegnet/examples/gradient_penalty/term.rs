//! The gradient-penalty term of the example: the squared norm of the
//! photometric loss's gradient with respect to the disparity, a term that
//! needs the gradient of a gradient (`autograd::grad_vars` with
//! `create_graph`).

use autograd::{enable_grad, grad_vars, is_grad_enabled, Var};
use dispsegnet::loss::{photometric, LossCache, LossInputs, LossTerm};
use dispsegnet::model::Outputs;

/// `mean over pixels of (n · ∂L_p/∂D)²` per view, averaged over the two
/// views: L_p the photometric term of SPEC §4 (SSIM, L1 and gradient L1)
/// between a view and its reconstruction from the other, D that view's
/// refined disparity, n its pixel count (so that `n · ∂L_p/∂D` is the
/// gradient of the photometric error summed rather than averaged over
/// pixels: of the same size at any resolution). It penalises disparities
/// where a small change would change the photometric error much: steep,
/// unstable points of the data term.
pub struct GradientPenalty;

impl GradientPenalty {
    /// One view: `image` seen from the other view's `source` through
    /// `disp`, warped with `sign`.
    fn view(&self, image: &Var, source: &Var, disp: &Var, sign: f64) -> Var {
        // Under no_grad (the audit's evaluations, validation) the
        // disparity is a constant: differentiate with respect to a leaf of
        // its value instead.
        let disp = if disp.requires_grad() {
            disp.clone()
        } else {
            Var::param(disp.value())
        };
        let loss = photometric(image, &source.warp(&disp, sign));
        let one = Var::constant(loss.value().ones_like());
        let g = grad_vars(&loss, &one, &[&disp], true)
            .unwrap_or_else(|e| panic!("gradient_penalty: {e}"))
            .remove(0)
            .expect("the photometric loss depends on the disparity");
        let n = disp.value().numel() as f64;
        g.mul_scalar(n).square().mean_all()
    }
}

impl LossTerm for GradientPenalty {
    fn name(&self) -> &str {
        "gradient_penalty"
    }

    fn compute(&self, out: &Outputs, batch: &LossInputs, _cache: &mut LossCache) -> Var {
        let recording = is_grad_enabled();
        let value = enable_grad(|| {
            let left = Var::constant(batch.left.clone());
            let right = Var::constant(batch.right.clone());
            // I_L' = warp(I_R, D_L, −1), I_R' = warp(I_L, D_R, +1), as SPEC §3.
            let l = self.view(&left, &right, &out.left.disp, -1.0);
            let r = self.view(&right, &left, &out.right.disp, 1.0);
            l.add(&r).mul_scalar(0.5)
        });
        if recording {
            value
        } else {
            Var::constant(value.value())
        }
    }
}

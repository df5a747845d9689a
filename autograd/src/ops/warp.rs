//! The horizontal warp of SPEC §3, and the ops its graph-building rule
//! records: the image gradient (the warp's adjoint) and the slope along
//! the disparity, each differentiable again.

use crate::Var;

impl Var {
    /// Sample the image `self` (`N×C×H×W`) at `(x + sign·disp(x, y), y)`,
    /// linearly along x, the position clamped to `[0, W − 1]`. Gradients
    /// flow to the image and to the disparity (`N×1×H×W`).
    pub fn warp(&self, disp: &Var, sign: f64) -> Var {
        let (img, d) = (self.value(), disp.value());
        let y = img.warp(&d, sign);
        let (want_img, want_disp) = (self.requires_grad(), disp.requires_grad());
        let (gimg, gd) = (img.clone(), d.clone());
        Var::from_op_with_graph(
            "warp",
            y,
            &[self, disp],
            move |g| {
                vec![
                    want_img.then(|| g.warp_backward_image(&d, sign)),
                    want_disp.then(|| img.warp_backward_disp(&d, g, sign)),
                ]
            },
            move |g, n| {
                let d = n.input(1, &gd);
                vec![
                    want_img.then(|| g.warp_backward_image(&d, sign)),
                    want_disp.then(|| slope_sum(g, &n.input(0, &gimg), &d, sign)),
                ]
            },
        )
    }

    /// The gradient of [`Var::warp`] with respect to the image, `self`
    /// being the output's gradient: each value scattered to its sample's
    /// two pixels. Linear in `self`; gradients flow to it and to the
    /// disparity.
    pub fn warp_backward_image(&self, disp: &Var, sign: f64) -> Var {
        let (g, d) = (self.value(), disp.value());
        let y = g.warp_backward_image(&d, sign);
        let (gg, gd) = (g.clone(), d.clone());
        Var::from_op_with_graph(
            "warp_backward_image",
            y,
            &[self, disp],
            move |u| {
                // ⟨u, scatter(g)⟩ = ⟨warp(u), g⟩.
                vec![
                    Some(u.warp(&d, sign)),
                    Some(u.warp_backward_disp(&d, &g, sign)),
                ]
            },
            move |u, n| {
                let d = n.input(1, &gd);
                vec![
                    Some(u.warp(&d, sign)),
                    Some(slope_sum(&n.input(0, &gg), u, &d, sign)),
                ]
            },
        )
    }

    /// `∂ warp(self, disp) / ∂ disp` per channel (see
    /// `Tensor::warp_slope`): linear in the image `self`, piecewise
    /// constant in the disparity, so its gradient to the disparity is zero
    /// (almost everywhere: the slope jumps where a sample crosses a pixel).
    pub fn warp_slope(&self, disp: &Var, sign: f64) -> Var {
        let d = disp.value();
        let y = self.value().warp_slope(&d, sign);
        let gd = d.clone();
        Var::from_op_with_graph(
            "warp_slope",
            y,
            &[self, disp],
            move |u| vec![Some(u.warp_slope_backward(&d, sign)), None],
            move |u, n| vec![Some(u.warp_slope_backward(&n.input(1, &gd), sign)), None],
        )
    }

    /// The adjoint of [`Var::warp_slope`] in the image (see
    /// `Tensor::warp_slope_backward`); its gradient is the slope again.
    pub fn warp_slope_backward(&self, disp: &Var, sign: f64) -> Var {
        let d = disp.value();
        let y = self.value().warp_slope_backward(&d, sign);
        let gd = d.clone();
        Var::from_op_with_graph(
            "warp_slope_backward",
            y,
            &[self, disp],
            move |u| vec![Some(u.warp_slope(&d, sign)), None],
            move |u, n| vec![Some(u.warp_slope(&n.input(1, &gd), sign)), None],
        )
    }
}

/// The warp's disparity gradient in `Var` ops: `Σ_c g · slope(img)`, the
/// channel sum of the output gradient `g` times the image's slope.
fn slope_sum(g: &Var, img: &Var, disp: &Var, sign: f64) -> Var {
    g.mul(&img.warp_slope(disp, sign)).sum(&[1], true)
}

//! The horizontal warp of SPEC §3.

use crate::Var;

impl Var {
    /// Sample the image `self` (`N×C×H×W`) at `(x + sign·disp(x, y), y)`,
    /// linearly along x, the position clamped to `[0, W − 1]`. Gradients
    /// flow to the image and to the disparity (`N×1×H×W`).
    pub fn warp(&self, disp: &Var, sign: f64) -> Var {
        let (img, d) = (self.value(), disp.value());
        let y = img.warp(&d, sign);
        let (want_img, want_disp) = (self.requires_grad(), disp.requires_grad());
        Var::from_op("warp", y, &[self, disp], move |g| {
            vec![
                want_img.then(|| g.warp_backward_image(&d, sign)),
                want_disp.then(|| img.warp_backward_disp(&d, g, sign)),
            ]
        })
    }
}

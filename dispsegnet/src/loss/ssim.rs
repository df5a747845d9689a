//! The SSIM distance of SPEC §4, composed from primitives.

use autograd::Var;

const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// clamp((1 − SSIM(x, y)) / 2, 0, 1) per pixel and channel, with local
/// statistics from 3×3 average pooling without padding: `N×C×H×W` inputs
/// give `N×C×(H−2)×(W−2)`.
pub fn ssim_dist(x: &Var, y: &Var) -> Var {
    let pool = |v: &Var| v.avg_pool2d([3, 3], [1, 1], [0, 0], false);
    let mu_x = pool(x);
    let mu_y = pool(y);
    let mu_x2 = mu_x.square();
    let mu_y2 = mu_y.square();
    let mu_xy = mu_x.mul(&mu_y);
    let sigma_x = pool(&x.square()).sub(&mu_x2);
    let sigma_y = pool(&y.square()).sub(&mu_y2);
    let sigma_xy = pool(&x.mul(y)).sub(&mu_xy);
    let num = mu_xy
        .mul_scalar(2.0)
        .add_scalar(C1)
        .mul(&sigma_xy.mul_scalar(2.0).add_scalar(C2));
    let den = mu_x2
        .add(&mu_y2)
        .add_scalar(C1)
        .mul(&sigma_x.add(&sigma_y).add_scalar(C2));
    num.div(&den).affine(-0.5, 0.5).clamp(0.0, 1.0)
}

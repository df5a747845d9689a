//! The 3-D cost network of SPEC §2 (GC-Net style): four stride-2 encoder
//! levels and a deconv decoder with residual skips, shared by both views.

use autograd::Var;
use layers::Conv3d;
use tensor::Rng;

use super::blocks::{Cba3d, Deconv3d, Res3d};
use super::config::ModelConfig;

pub struct CostNet {
    pub e0: Cba3d,
    pub e1: Cba3d,
    pub e2: Cba3d,
    pub e3: Cba3d,
    pub e4: Cba3d,
    pub skip0: Res3d,
    pub skip1: Res3d,
    pub skip2: Res3d,
    pub skip3: Res3d,
    pub d3: Deconv3d,
    pub d2: Deconv3d,
    pub d1: Deconv3d,
    pub d0: Deconv3d,
    pub out: Conv3d,
}
layers::impl_module!(CostNet {
    e0,
    e1,
    e2,
    e3,
    e4,
    skip0,
    skip1,
    skip2,
    skip3,
    d3,
    d2,
    d1,
    d0,
    out
});

impl CostNet {
    pub fn new(cfg: &ModelConfig, rng: &mut Rng) -> CostNet {
        let f = cfg.features;
        CostNet {
            e0: Cba3d::new(2 * f, f, 3, 1, true, rng),
            e1: Cba3d::new(f, 2 * f, 3, 2, true, rng),
            e2: Cba3d::new(2 * f, 2 * f, 3, 2, true, rng),
            e3: Cba3d::new(2 * f, 2 * f, 3, 2, true, rng),
            e4: Cba3d::new(2 * f, 4 * f, 3, 2, true, rng),
            skip0: Res3d::new(f, rng),
            skip1: Res3d::new(2 * f, rng),
            skip2: Res3d::new(2 * f, rng),
            skip3: Res3d::new(2 * f, rng),
            d3: Deconv3d::new(4 * f, 2 * f, rng),
            d2: Deconv3d::new(2 * f, 2 * f, rng),
            d1: Deconv3d::new(2 * f, 2 * f, rng),
            d0: Deconv3d::new(2 * f, f, rng),
            out: Conv3d::new(f, 1, 3, 1, 1, 1, true, rng),
        }
    }

    /// `N×2F×L×h×w` volume → `N×1×L×h×w` cost.
    pub fn forward(&self, volume: &Var) -> Var {
        let x0 = self.e0.forward(volume);
        let x1 = self.e1.forward(&x0);
        let x2 = self.e2.forward(&x1);
        let x3 = self.e3.forward(&x2);
        let x4 = self.e4.forward(&x3);
        let y3 = self.d3.forward(&x4).add(&self.skip3.forward(&x3));
        let y2 = self.d2.forward(&y3).add(&self.skip2.forward(&x2));
        let y1 = self.d1.forward(&y2).add(&self.skip1.forward(&x1));
        let y0 = self.d0.forward(&y1).add(&self.skip0.forward(&x0));
        self.out.forward(&y0)
    }
}

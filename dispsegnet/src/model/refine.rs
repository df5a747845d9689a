//! The refinement network of SPEC §2: a residual correction of D_init from
//! D_init/maxdisp and the embedding.

use autograd::Var;
use layers::Conv2d;
use tensor::Rng;

use super::blocks::{Cba2d, Res2d};
use super::config::ModelConfig;

pub struct Refine {
    pub inp: Cba2d,
    pub res1: Res2d,
    pub res2: Res2d,
    pub out: Conv2d,
    maxdisp: f64,
}
layers::impl_module!(Refine {
    inp,
    res1,
    res2,
    out
});

impl Refine {
    pub fn new(cfg: &ModelConfig, rng: &mut Rng) -> Refine {
        let r = cfg.refine_channels;
        Refine {
            inp: Cba2d::new(1 + cfg.embed, r, 3, 1, 1, true, rng),
            res1: Res2d::new(r, rng),
            res2: Res2d::new(r, rng),
            out: Conv2d::new(r, 1, 3, 1, 1, 1, true, rng),
            maxdisp: cfg.maxdisp as f64,
        }
    }

    /// D = D_init + out(res2(res1(inp(concat(D_init / maxdisp, embedding))))).
    pub fn forward(&self, disp_init: &Var, embedding: &Var) -> Var {
        // Each map is freed once the next layer has consumed it.
        let h = {
            let x = Var::cat(&[&(disp_init / self.maxdisp), embedding], 1);
            let i = self.inp.forward(&x);
            drop(x);
            self.res1.forward(&i)
        };
        let h = {
            let h2 = self.res2.forward(&h);
            drop(h);
            h2
        };
        let out = self.out.forward(&h);
        drop(h);
        disp_init.add(&out)
    }
}

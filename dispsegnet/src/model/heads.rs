//! The heads on the trunk (SPEC §2): the stereo feature head on layer1 and
//! the PSP segmentation module on layer4.

use autograd::Var;
use layers::Conv2d;
use tensor::Rng;

use super::blocks::Cba2d;
use super::config::ModelConfig;

/// `inp` CBA 3×3 → F, `out` plain conv 3×3 F → F with bias.
pub struct StereoHead {
    pub inp: Cba2d,
    pub out: Conv2d,
}
layers::impl_module!(StereoHead { inp, out });

impl StereoHead {
    pub fn new(cfg: &ModelConfig, rng: &mut Rng) -> StereoHead {
        let f = cfg.features;
        StereoHead {
            inp: Cba2d::new(cfg.layer1_channels(), f, 3, 1, 1, true, rng),
            out: Conv2d::new(f, f, 3, 1, 1, 1, true, rng),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        self.out.forward(&self.inp.forward(x))
    }
}

/// Pooling windows of the three PSP branches.
const PSP_BINS: [usize; 3] = [2, 4, 8];

/// The PSP module: three pooled branches (in/4 channels each), `mix`,
/// `embed` (E channels) and `classifier` (the class logits).
pub struct Psp {
    pub branches: Vec<Cba2d>,
    pub mix: Cba2d,
    pub embed: Cba2d,
    pub classifier: Conv2d,
}
layers::impl_module!(Psp {
    branches,
    mix,
    embed,
    classifier
});

impl Psp {
    pub fn new(cfg: &ModelConfig, rng: &mut Rng) -> Psp {
        let cin = cfg.trunk_channels();
        let quarter = cin / 4;
        let branches = PSP_BINS
            .iter()
            .map(|_| Cba2d::new(cin, quarter, 1, 1, 1, true, rng))
            .collect();
        Psp {
            branches,
            mix: Cba2d::new(cin + PSP_BINS.len() * quarter, cfg.psp, 1, 1, 1, true, rng),
            embed: Cba2d::new(cfg.psp, cfg.embed, 1, 1, 1, true, rng),
            classifier: Conv2d::new(cfg.psp, cfg.classes, 1, 1, 0, 1, true, rng),
        }
    }

    /// The embedding and the logits, at the input's resolution (1/8).
    pub fn forward(&self, x: &Var) -> (Var, Var) {
        let s = x.shape();
        let size = [s[2], s[3]];
        let pooled: Vec<Var> = self
            .branches
            .iter()
            .zip(PSP_BINS)
            .map(|(b, k)| {
                let p = x.avg_pool2d([k, k], [k, k], [0, 0], true);
                b.forward(&p).resize_bilinear(size, false)
            })
            .collect();
        let mut parts = vec![x];
        parts.extend(pooled.iter());
        let m = self.mix.forward(&Var::cat(&parts, 1));
        (self.embed.forward(&m), self.classifier.forward(&m))
    }
}

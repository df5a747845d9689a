//! DispSegNet (SPEC §2): a shared ResNet trunk, a stereo head, a 3-D cost
//! network with a soft argmin, a PSP segmentation head and a refinement
//! network, built from `layers` modules with PyTorch's parameter names.

mod blocks;
mod config;
mod cost;
mod fold;
mod heads;
mod outputs;
mod refine;
mod soft_argmin;
mod trunk;

use autograd::Var;
use tensor::{PadMode, Rng, View};

pub use blocks::{Bottleneck, Cba, Cba2d, Cba3d, Deconv3d, Res2d, Res3d};
pub use config::{ModelConfig, Preset, LEAKY_SLOPE, SIZE_MULTIPLE};
pub use cost::CostNet;
pub use heads::{Psp, StereoHead};
pub use outputs::{Outputs, ViewOutputs, OUTPUT_NAMES};
pub use refine::Refine;
pub use soft_argmin::{disparity_from_cost, soft_argmin};
pub use trunk::Trunk;

/// The network. Its parameters and running statistics are visited (as
/// `layers::Module`) under the names of `params-<preset>.txt`.
pub struct DispSegNet {
    config: ModelConfig,
    pub trunk: Trunk,
    pub stereo_head: StereoHead,
    pub seg: Psp,
    pub cost: CostNet,
    pub refine: Option<Refine>,
}
layers::impl_module!(DispSegNet {
    trunk,
    stereo_head,
    seg,
    cost,
    refine
});

/// `n` rounded up to a multiple of `m`.
fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m) * m
}

impl DispSegNet {
    /// A network with PyTorch's default initialisation drawn from `seed`,
    /// in float32 and training mode (convert with `Module::to_dtype`,
    /// switch with `Module::eval`).
    pub fn new(config: ModelConfig, seed: u64) -> Result<DispSegNet, crate::Error> {
        config.validate()?;
        let mut rng = Rng::new(seed);
        let rng = &mut rng;
        Ok(DispSegNet {
            trunk: Trunk::new(&config, rng),
            stereo_head: StereoHead::new(&config, rng),
            seg: Psp::new(&config, rng),
            cost: CostNet::new(&config, rng),
            refine: config.refine.then(|| Refine::new(&config, rng)),
            config,
        })
    }

    /// A preset's network.
    pub fn preset(preset: Preset, seed: u64) -> DispSegNet {
        DispSegNet::new(ModelConfig::preset(preset), seed).expect("presets are valid")
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Both views' outputs for `N×3×H×W` images in [−1, 1] of any size:
    /// they are padded (replicating the edge) on the bottom and right to
    /// multiples of 64, and every output is cropped back to H×W.
    ///
    /// Batch-norm order (SPEC §2): trunk, stereo head and PSP run once on
    /// both views stacked left first; the cost network (with the soft
    /// argmin) and the refinement run once per view, left then right.
    pub fn forward(&self, left: &Var, right: &Var) -> Outputs {
        let (ls, rs) = (left.shape(), right.shape());
        assert!(
            ls.len() == 4 && ls[1] == 3 && ls == rs,
            "DispSegNet::forward: left {ls:?} and right {rs:?} must both be N×3×H×W"
        );
        let (n, h, w) = (ls[0], ls[2], ls[3]);
        let (hp, wp) = (round_up(h, SIZE_MULTIPLE), round_up(w, SIZE_MULTIPLE));
        let pad = |x: &Var| {
            if (hp, wp) == (h, w) {
                x.clone()
            } else {
                x.pad(
                    &[(0, 0), (0, 0), (0, hp - h), (0, wp - w)],
                    PadMode::Replicate,
                )
            }
        };
        let crop = |x: Var| {
            if (hp, wp) == (h, w) {
                x
            } else {
                x.narrow(2, 0, h).narrow(3, 0, w)
            }
        };
        // In a block, so that without a graph the trunk's maps are freed
        // before the cost network runs.
        let images = [pad(left), pad(right)];
        let (features, embedding, logits) = {
            let (l1, l4) = self.trunk.forward(&Var::cat(&[&images[0], &images[1]], 0));
            let features = self.stereo_head.forward(&l1);
            let (embedding, logits) = self.seg.forward(&l4);
            (features, embedding, logits)
        };
        // The padded images stay only where the refinement reads them.
        let images = self.config.refine_image.then_some(images);
        let embedding_lo = embedding;
        let embedding = embedding_lo.resize_bilinear([hp, wp], false);
        let logits = logits.resize_bilinear([hp, wp], false);
        let (fl, fr) = (features.narrow(0, 0, n), features.narrow(0, n, n));
        let view = |i: usize, view: View| {
            // The volume and the cost are freed before the refinement runs.
            let disp_init = {
                let cost = self
                    .cost
                    .forward(&fl.cost_volume(&fr, self.config.levels(), view));
                disparity_from_cost(&cost, self.config.maxdisp, [hp, wp])
            };
            let emb = embedding.narrow(0, i * n, n);
            let disp = match &self.refine {
                Some(r) => r.forward(&disp_init, &emb, images.as_ref().map(|im| &im[i])),
                None => disp_init.clone(),
            };
            ViewOutputs {
                disp_init: crop(disp_init),
                disp: crop(disp),
                logits: crop(logits.narrow(0, i * n, n)),
                embedding: crop(emb),
                embedding_lo: embedding_lo.narrow(0, i * n, n),
            }
        };
        let left = view(0, View::Left);
        let right = view(1, View::Right);
        Outputs { left, right }
    }
}

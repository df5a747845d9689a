//! The shared ResNet-50 trunk (SPEC §2): stem, max-pool and four stages of
//! bottlenecks, layer3 and layer4 dilated so that the output stays at 1/8.

use autograd::Var;
use tensor::Rng;

use super::blocks::{Bottleneck, Cba2d};
use super::config::ModelConfig;

pub struct Trunk {
    pub stem: Cba2d,
    pub layer1: Vec<Bottleneck>,
    pub layer2: Vec<Bottleneck>,
    pub layer3: Vec<Bottleneck>,
    pub layer4: Vec<Bottleneck>,
}
layers::impl_module!(Trunk {
    stem,
    layer1,
    layer2,
    layer3,
    layer4
});

/// `blocks` bottlenecks of mid width `mid`; the first takes `cin` channels
/// and the stride.
fn stage(
    cin: usize,
    mid: usize,
    blocks: usize,
    stride: usize,
    dilation: usize,
    rng: &mut Rng,
) -> Vec<Bottleneck> {
    (0..blocks)
        .map(|i| {
            let (c, s) = if i == 0 { (cin, stride) } else { (4 * mid, 1) };
            Bottleneck::new(c, mid, s, dilation, rng)
        })
        .collect()
}

fn run(blocks: &[Bottleneck], x: &Var) -> Var {
    blocks.iter().fold(x.clone(), |h, b| b.forward(&h))
}

impl Trunk {
    pub fn new(cfg: &ModelConfig, rng: &mut Rng) -> Trunk {
        let w = cfg.width;
        let stem = Cba2d::new(3, w, 7, 2, 1, true, rng);
        let layer1 = stage(w, w, cfg.blocks[0], 1, 1, rng);
        let layer2 = stage(4 * w, 2 * w, cfg.blocks[1], 2, 1, rng);
        let layer3 = stage(8 * w, 4 * w, cfg.blocks[2], 1, 2, rng);
        let layer4 = stage(16 * w, 8 * w, cfg.blocks[3], 1, 4, rng);
        Trunk {
            stem,
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }

    /// layer1's output (4·width channels at 1/4) and layer4's (32·width at 1/8).
    pub fn forward(&self, x: &Var) -> (Var, Var) {
        // Each map is freed once the next stage has consumed it.
        let l1 = {
            let x = self.stem.forward(x).max_pool2d([3, 3], [2, 2], [1, 1]);
            run(&self.layer1, &x)
        };
        let l3 = run(&self.layer3, &run(&self.layer2, &l1));
        let l4 = run(&self.layer4, &l3);
        (l1, l4)
    }
}

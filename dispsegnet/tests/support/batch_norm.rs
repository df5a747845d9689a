//! Batch-norm statistics, γ and β other than a fresh network's.

use dispsegnet::model::DispSegNet;
use layers::Module;
use tensor::{Rng, Tensor};

/// Set every batch norm's running mean, running variance, γ and β to
/// random values (drawn from `seed`) other than the initial 0, 1, 1 and 0
/// (the same for every network built with one seed): with fresh ones the
/// evaluation's folded bias is 0 and every channel's scale the same, so a
/// fold that mixed up channels or dropped the bias would go unseen.
pub fn randomise_batch_norms(m: &DispSegNet, seed: u64) {
    let mut rng = Rng::new(seed);
    let mut draw = |t: &Tensor, lo: f64| {
        Tensor::rand_uniform(t.shape(), lo, lo + 1.0, t.dtype(), &mut rng).to_device(t.device())
    };
    let params = m.named_params();
    for (name, b) in m.named_buffers() {
        if let Some(bn) = name.strip_suffix(".running_mean") {
            b.set(draw(&b.get(), -0.5));
            for (suffix, lo) in [(".weight", 0.5), (".bias", -0.5)] {
                let (_, p) = params
                    .iter()
                    .find(|(n, _)| *n == format!("{bn}{suffix}"))
                    .unwrap_or_else(|| panic!("{bn}{suffix}: no such parameter"));
                p.set_value(draw(&p.value(), lo));
            }
        } else if name.ends_with(".running_var") {
            b.set(draw(&b.get(), 0.5));
        }
    }
}

//! A loss of your own on DispSegNet: the paper's total loss plus an extra
//! term, a few Adam steps with the feature trunk frozen, and each step's
//! losses, the gradient norm of one refinement weight and how many trunk
//! parameters got a gradient (none: frozen).
//!
//!     cargo run --release -p dispsegnet --example custom_loss
//!
//! The extra term here asks the two views' mean disparities to agree; put
//! any differentiable function of the outputs in its place, and audit its
//! gradient in float64 with `autograd::gradcheck` (README, "Auditing
//! gradients").

use autograd::Var;
use dispsegnet::loss::{total_loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Preset};
use layers::{Adam, Module};
use tensor::{DType, Rng, Tensor};

fn main() {
    let model = DispSegNet::preset(Preset::Tiny, 0);
    model.train();
    let params = model.named_params();
    let watched = params
        .iter()
        .find(|(name, _)| name.starts_with("refine."))
        .map(|(name, p)| (name.clone(), p.clone()))
        .expect("the tiny preset has a refinement stage");
    let mut adam = Adam::new(params, 1e-3);
    // The trunk keeps its weights and, frozen, collects no gradient.
    adam.freeze("trunk");

    let mut rng = Rng::new(0);
    let mut image = || Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F32, &mut rng);
    let inputs = LossInputs {
        left: image(),
        right: image(),
        labels: None,
    };
    let weights = LossWeights::default();
    for step in 1..=3 {
        adam.zero_grad();
        let out = model.forward(
            &Var::constant(inputs.left.clone()),
            &Var::constant(inputs.right.clone()),
        );
        let (paper, _terms) = total_loss(&out, &inputs, &weights);
        let extra = out
            .left
            .disp
            .mean_all()
            .sub(&out.right.disp.mean_all())
            .square();
        let loss = paper.add(&extra.mul_scalar(0.01));
        loss.backward()
            .expect("the loss depends on the unfrozen parameters");
        let grad_norm = watched
            .1
            .grad()
            .map_or(0.0, |g| g.square().sum_all().item().sqrt());
        let trunk_grads = adam
            .params()
            .iter()
            .filter(|(name, p)| name.starts_with("trunk.") && p.grad().is_some())
            .count();
        println!(
            "step {step}: paper loss {:.5}, extra term {:.3e}, |d loss / d {}| = {grad_norm:.3e}, trunk gradients {trunk_grads}",
            paper.value().item(),
            extra.value().item(),
            watched.0
        );
        adam.step();
    }
}

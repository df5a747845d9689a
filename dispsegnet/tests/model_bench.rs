//! Timings of the network on the CPU, run by hand (they are ignored by
//! default): one at a time, so that `/usr/bin/time -v` gives each one's
//! peak memory, e.g.
//! `/usr/bin/time -v target/debug/deps/model_bench-* --ignored --exact paper_forward_384x1280 --nocapture`
//! after `cargo test -p dispsegnet --test model_bench --no-run` (the test
//! profile is optimised).

use std::time::Instant;

use autograd::{no_grad, Var};
use dispsegnet::loss::{total_loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Preset};
use layers::{Adam, Module};
use tensor::{DType, Rng, Tensor};

fn pair(h: usize, w: usize) -> LossInputs {
    let mut rng = Rng::new(0);
    let left = Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F32, &mut rng);
    let right = Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F32, &mut rng);
    let labels: Vec<f32> = (0..h * w).map(|_| rng.below(19) as f32).collect();
    LossInputs {
        left,
        right,
        labels: Some(Tensor::from_vec(labels, &[1, h, w])),
    }
}

/// One training step's forward pass, loss and backward pass; the loss.
fn forward_backward(model: &DispSegNet, x: &LossInputs) -> f64 {
    let out = model.forward(
        &Var::constant(x.left.clone()),
        &Var::constant(x.right.clone()),
    );
    let (loss, _) = total_loss(&out, x, &LossWeights::paper());
    loss.backward();
    loss.value().item()
}

fn seconds(t: Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

#[test]
#[ignore]
fn paper_forward_backward_64x128() {
    let model = DispSegNet::preset(Preset::Paper, 0);
    model.train();
    let x = pair(64, 128);
    for i in 0..2 {
        model.zero_grad();
        let t = Instant::now();
        let loss = forward_backward(&model, &x);
        println!(
            "paper 64×128 forward+backward #{i}: {:.3} s (loss {loss:.4})",
            seconds(t)
        );
    }
}

#[test]
#[ignore]
fn paper_forward_384x1280() {
    let model = DispSegNet::preset(Preset::Paper, 0);
    model.eval();
    let x = pair(384, 1280);
    let (l, r) = (
        Var::constant(x.left.clone()),
        Var::constant(x.right.clone()),
    );
    let t = Instant::now();
    let out = no_grad(|| model.forward(&l, &r));
    println!(
        "paper 384×1280 forward (evaluation, no graph): {:.3} s; disparity {:?}",
        seconds(t),
        out.left.disp.shape()
    );
}

#[test]
#[ignore]
fn tiny_train_step_128x256() {
    let model = DispSegNet::preset(Preset::Tiny, 0);
    model.train();
    let mut adam = Adam::new(model.named_params(), 2e-4);
    let x = pair(128, 256);
    let mut times = Vec::new();
    for _ in 0..6 {
        let t = Instant::now();
        adam.zero_grad();
        forward_backward(&model, &x);
        adam.step();
        times.push(seconds(t));
    }
    println!("tiny 128×256 training steps (forward+backward+Adam), s: {times:.3?}");
    times.remove(0);
    times.sort_by(f64::total_cmp);
    println!("median after the first: {:.3} s", times[times.len() / 2]);
}

//! The whole tiny model on CUDA against the CPU: evaluation outputs, the
//! training loss, every parameter's gradient and the running statistics
//! after one training forward. Skips without a GPU. (Adam's kernel has its
//! own test: one step turns near-zero gradients into ±lr, so its result is
//! compared element-wise there, not here.)
#![cfg(feature = "cuda")]

use autograd::{no_grad, Var};
use dispsegnet::loss::{total_loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Outputs, Preset};
use layers::Module;
use tensor::{DType, Device, Rng, Tensor};

/// Agreement asked of the f32 model: relative to each tensor's largest
/// magnitude (the sums of the CPU and the GPU run in different orders).
const RTOL: f64 = 1e-3;

fn gpu() -> Option<Device> {
    if tensor::cuda::available() {
        Some(Device::Cuda(0))
    } else {
        eprintln!("skipped: no CUDA driver or GPU on this machine");
        None
    }
}

fn max_rel_diff(cpu: &Tensor, gpu: &Tensor) -> f64 {
    assert_eq!(cpu.shape(), gpu.shape());
    let (a, b) = (cpu.to_vec_f64(), gpu.to_vec_f64());
    let scale = a.iter().fold(0f64, |m, x| m.max(x.abs())).max(1e-12);
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs() / scale)
        .fold(0.0, f64::max)
}

fn check(what: &str, cpu: &Tensor, gpu: &Tensor, worst: &mut f64) {
    let d = max_rel_diff(cpu, gpu);
    assert!(
        d <= RTOL,
        "{what}: CUDA differs from CPU by {d:.3e} (relative), more than {RTOL:e}"
    );
    *worst = worst.max(d);
}

fn outputs_of(o: &Outputs) -> Vec<(String, Tensor)> {
    let mut v = Vec::new();
    for (view, vo) in [("left", &o.left), ("right", &o.right)] {
        v.push((format!("disp_init.{view}"), vo.disp_init.value()));
        v.push((format!("disp.{view}"), vo.disp.value()));
        v.push((format!("logits.{view}"), vo.logits.value()));
        v.push((format!("embedding.{view}"), vo.embedding.value()));
    }
    v
}

fn pair(h: usize, w: usize, seed: u64) -> LossInputs {
    let mut rng = Rng::new(seed);
    let img = |rng: &mut Rng| Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F32, rng);
    let labels: Vec<f32> = (0..h * w)
        .map(|_| (rng.next_f64() * 19.0).floor() as f32)
        .collect();
    LossInputs {
        left: img(&mut rng),
        right: img(&mut rng),
        labels: Some(Tensor::from_vec(labels, &[1, h, w])),
    }
}

fn on(inputs: &LossInputs, dev: Device) -> LossInputs {
    LossInputs {
        left: inputs.left.to_device(dev),
        right: inputs.right.to_device(dev),
        labels: inputs.labels.as_ref().map(|l| l.to_device(dev)),
    }
}

#[test]
fn tiny_model_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let (cpu, cuda) = (
        DispSegNet::preset(Preset::Tiny, 7),
        DispSegNet::preset(Preset::Tiny, 7),
    );
    cuda.to_device(dev);
    let host = pair(64, 128, 1);
    let inputs = on(&host, dev);
    let mut worst = 0.0f64;

    // Evaluation outputs.
    cpu.eval();
    cuda.eval();
    let fwd = |m: &DispSegNet, i: &LossInputs| {
        no_grad(|| {
            m.forward(
                &Var::constant(i.left.clone()),
                &Var::constant(i.right.clone()),
            )
        })
    };
    for ((name, a), (_, b)) in outputs_of(&fwd(&cpu, &host))
        .iter()
        .zip(outputs_of(&fwd(&cuda, &inputs)))
    {
        assert_eq!(b.device(), dev, "{name} stays on the GPU");
        check(&format!("eval {name}"), a, &b, &mut worst);
    }

    // Training forward, loss, backward.
    cpu.train();
    cuda.train();
    let weights = LossWeights::default();
    let step = |m: &DispSegNet, i: &LossInputs| {
        let out = m.forward(
            &Var::constant(i.left.clone()),
            &Var::constant(i.right.clone()),
        );
        let (loss, _) = total_loss(&out, i, &weights);
        loss.backward();
        loss.value()
    };
    check(
        "training loss",
        &step(&cpu, &host),
        &step(&cuda, &inputs),
        &mut worst,
    );
    let (gc, gg) = (cpu.named_params(), cuda.named_params());
    for ((name, a), (_, b)) in gc.iter().zip(&gg) {
        let (ga, gb) = (a.grad().expect("cpu grad"), b.grad().expect("cuda grad"));
        check(&format!("gradient of {name}"), &ga, &gb, &mut worst);
    }
    for ((name, a), (_, b)) in cpu.named_buffers().iter().zip(cuda.named_buffers()) {
        check(&format!("buffer {name}"), &a.get(), &b.get(), &mut worst);
    }

    eprintln!("tiny model on CUDA: worst relative difference {worst:.3e} over outputs, loss, {} gradients, and buffers", gc.len());
}

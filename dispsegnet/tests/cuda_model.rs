//! The whole tiny model on CUDA against the CPU: evaluation outputs, the
//! training loss, every parameter's gradient and the running statistics
//! after one training forward. Skips without a GPU. (Adam's kernel has its
//! own test: one step turns near-zero gradients into ±lr, so its result is
//! compared element-wise there, not here.)
//!
//! A float64 run on the CPU gives each gradient's exact value, for two
//! kinds of gradient where two f32 runs cannot agree to 1e-3:
//! - zero in exact arithmetic, where f32 holds only rounding, different on
//!   each side: `cost.out.bias`, since the softmax over disparity levels
//!   ignores a shift of all levels. Each f32 side is asked to be
//!   rounding-sized.
//! - ill-conditioned in f32: in training mode the batch statistics'
//!   backward cancels, and the CPU's own f32 gradients are up to 4.7e-3
//!   from float64 here (the stem's weight 1.6e-3; 4.4e-4 at worst in
//!   evaluation mode). Two runs each ε from the exact value may differ by
//!   2ε, so a gradient is asked to agree within 1e-3 or, where larger,
//!   twice the CPU's own error.
#![cfg(feature = "cuda")]

use autograd::{no_grad, Var};
use dispsegnet::loss::{total_loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Outputs, Preset};
use layers::Module;
use tensor::{DType, Device, Rng, Tensor};

/// Agreement asked of the f32 model: the relative error of the golden
/// README, ‖cuda − cpu‖ / ‖cpu‖ over each tensor, "1e-3 through the whole
/// model" (the sums of the CPU and the GPU run in different orders).
const RTOL: f64 = 1e-3;

/// A gradient is zero in exact arithmetic where its float64 value is below
/// this fraction of the network's largest gradient (cost.out.bias: 4e-16;
/// the smallest true gradient: 3e-3) ...
const EXACT_ZERO: f64 = 1e-9;
/// ... and is then rounding-sized in f32 below this fraction (the CPU's
/// cost.out.bias: 4e-7).
const ROUNDING: f64 = 1e-5;

/// The GPU, or `None` with the reason printed; where
/// `DISPSEGNET_REQUIRE_CUDA=1` asks for CUDA (`scripts/cuda-run.sh`), a
/// missing GPU fails the test instead.
fn gpu() -> Option<Device> {
    let Err(why) = tensor::device::check_available(Device::Cuda(0)) else {
        return Some(Device::Cuda(0));
    };
    if std::env::var("DISPSEGNET_REQUIRE_CUDA").as_deref() == Ok("1") {
        panic!("DISPSEGNET_REQUIRE_CUDA=1, but {why}");
    }
    eprintln!("skipped: {why}");
    None
}

fn max_abs(t: &Tensor) -> f64 {
    t.to_vec_f64().iter().fold(0f64, |m, x| m.max(x.abs()))
}

/// ‖gpu − cpu‖ / ‖cpu‖ (the absolute ‖gpu‖ where ‖cpu‖ = 0).
fn rel_error(cpu: &Tensor, gpu: &Tensor) -> f64 {
    assert_eq!(cpu.shape(), gpu.shape());
    let (a, b) = (cpu.to_vec_f64(), gpu.to_vec_f64());
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let diff = norm(&mut a.iter().zip(&b).map(|(x, y)| x - y));
    let scale = norm(&mut a.iter().copied());
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

fn check(what: &str, cpu: &Tensor, gpu: &Tensor, worst: &mut f64) {
    let d = rel_error(cpu, gpu);
    assert!(
        d <= RTOL,
        "{what}: CUDA differs from CPU by {d:.3e} (relative), more than {RTOL:e}"
    );
    *worst = worst.max(d);
}

/// The widest gradient tolerance: twice 5e-3. The CPU's f32 gradients of
/// the tiny model sit up to 6e-3 from float64, and f32 rounding of the
/// weights alone moves the exact gradients by as much (the golden runner
/// measures it: 5.9e-3); a CPU error beyond that is a CPU bug, which must
/// not loosen the GPU's check to match.
const GRAD_CAP: f64 = 1e-2;

/// The tolerance of a gradient whose float64 value is `exact`: 1e-3, or
/// twice the CPU's own f32 error where that is larger, at most `GRAD_CAP`.
fn gradient_tolerance(exact: &Tensor, cpu: &Tensor) -> f64 {
    RTOL.max(2.0 * rel_error(exact, cpu)).min(GRAD_CAP)
}

fn outputs_of(o: &Outputs) -> Vec<(String, Tensor)> {
    let mut v = Vec::new();
    for (view, vo) in [("left", &o.left), ("right", &o.right)] {
        v.push((format!("disp_init.{view}"), vo.disp_init.value()));
        v.push((format!("disp.{view}"), vo.disp.value()));
        v.push((format!("logits.{view}"), vo.logits.value()));
        v.push((format!("embedding.{view}"), vo.embedding.value()));
        v.push((format!("embedding_lo.{view}"), vo.embedding_lo.value()));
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

fn in_f64(inputs: &LossInputs) -> LossInputs {
    LossInputs {
        left: inputs.left.to_dtype(DType::F64),
        right: inputs.right.to_dtype(DType::F64),
        labels: inputs.labels.as_ref().map(|l| l.to_dtype(DType::F64)),
    }
}

/// Batch-norm statistics, γ and β other than the initial 0, 1, 1 and 0
/// (the same for every network built with one seed): with fresh ones the
/// evaluation's folded bias is 0 and every channel's scale the same, so a
/// fold that mixed up channels or dropped the bias would go unseen.
fn randomise_batch_norms(m: &DispSegNet) {
    let mut rng = Rng::new(11);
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

#[test]
fn tiny_model_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let (cpu, cuda) = (
        DispSegNet::preset(Preset::Tiny, 7),
        DispSegNet::preset(Preset::Tiny, 7),
    );
    randomise_batch_norms(&cpu);
    randomise_batch_norms(&cuda);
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
        let (loss, _) = total_loss(&out, i, &weights).unwrap();
        loss.backward().unwrap();
        loss.value()
    };
    check(
        "training loss",
        &step(&cpu, &host),
        &step(&cuda, &inputs),
        &mut worst,
    );
    let exact = DispSegNet::preset(Preset::Tiny, 7);
    randomise_batch_norms(&exact);
    exact.to_dtype(DType::F64);
    exact.train();
    step(&exact, &in_f64(&host));
    let (gc, gg, ge) = (
        cpu.named_params(),
        cuda.named_params(),
        exact.named_params(),
    );
    let grad = |p: &Var| p.grad().expect("every parameter gets a gradient");
    let largest = ge
        .iter()
        .map(|(_, p)| max_abs(&grad(p)))
        .fold(0.0, f64::max);
    let (mut exact_zeros, mut widened) = (Vec::new(), Vec::new());
    for (((name, a), (_, b)), (_, e)) in gc.iter().zip(&gg).zip(&ge) {
        let (ga, gb, ge) = (grad(a), grad(b), grad(e));
        if max_abs(&ge) <= EXACT_ZERO * largest {
            for (side, g) in [("CPU", &ga), ("CUDA", &gb)] {
                let r = max_abs(g) / largest;
                assert!(
                    r <= ROUNDING,
                    "gradient of {name} is zero in exact arithmetic, but on the {side} {r:.3e} of the largest gradient, more than rounding ({ROUNDING:e})"
                );
            }
            exact_zeros.push(name.clone());
            continue;
        }
        let (d, tol) = (rel_error(&ga, &gb), gradient_tolerance(&ge, &ga));
        assert!(
            d <= tol,
            "gradient of {name}: CUDA differs from CPU by {d:.3e} (relative), more than {tol:.3e} (1e-3, or twice the CPU's own error against float64, at most 1e-2)"
        );
        if d > RTOL {
            widened.push(format!(
                "{name} {d:.2e} (CPU against float64 {:.2e})",
                tol / 2.0
            ));
        } else {
            worst = worst.max(d);
        }
    }
    for ((name, a), (_, b)) in cpu.named_buffers().iter().zip(cuda.named_buffers()) {
        check(&format!("buffer {name}"), &a.get(), &b.get(), &mut worst);
    }

    eprintln!(
        "tiny model on CUDA: worst relative difference {worst:.3e} over outputs, loss, buffers and {} of {} gradients; beyond 1e-3 but within twice the CPU's own f32 error: {widened:?}; zero in exact arithmetic, rounding-sized on both sides: {exact_zeros:?}",
        gc.len() - exact_zeros.len() - widened.len(),
        gc.len()
    );
}

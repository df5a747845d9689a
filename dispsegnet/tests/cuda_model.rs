//! The whole tiny model on CUDA against the CPU: evaluation outputs, the
//! training loss, every parameter's gradient and the running statistics
//! after one training forward. Skips without a GPU. (Adam's kernel has its
//! own test: one step turns near-zero gradients into ±lr, so its result is
//! compared element-wise there, not here.)
//!
//! A float64 run on the CPU gives each gradient's exact value, for three
//! kinds of gradient where two f32 runs cannot agree to 1e-3:
//! - zero in exact arithmetic, where f32 holds only rounding, different on
//!   each side: `cost.out.bias`, since the softmax over disparity levels
//!   ignores a shift of all levels. Each f32 side is asked to be
//!   rounding-sized.
//! - ill-conditioned in f32: in training mode the batch statistics'
//!   backward cancels; the CPU's own f32 gradients are up to 1.2e-2 from
//!   float64 here, the GPU's up to 6e-4 (its reductions run in another
//!   order). Two runs each ε from the exact value may differ by 2ε, so
//!   each side is measured against float64, not against the other: the
//!   GPU's gradient is asked to be within 1e-3 of the exact one or, where
//!   larger, within twice the CPU's own error.
//! - a sum that cancels: `refine.out.bias` is the sum of ∂L/∂D over both
//!   views' pixels, which cancel (Σ|∂L/∂D| / |Σ ∂L/∂D| = 2.2e3), so each
//!   term's f32 rounding is multiplied by up to that ratio. On an H100:
//!   CUDA 5.7e-3 and CPU 9.0e-5 from float64, while CUDA's ∂L/∂D itself is
//!   2.3e-4 from it. Each side is held to the triangle inequality,
//!   |Σĝ − Σg| ≤ Σ|ĝ − g|, with its terms' errors measured (CUDA 1.6e-2).
#![cfg(feature = "cuda")]

mod support;

use autograd::{no_grad, Var};
use dispsegnet::loss::{total_loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Outputs, Preset};
use layers::Module;
use support::batch_norm::randomise_batch_norms;
use support::gpu::gpu;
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

/// The most the CPU's f32 gradients may be from float64 here: twice the
/// worst error of PyTorch's own float32 pass that the golden README
/// measured (1.3e-2, "on another draw"); with the randomised statistics the
/// CPU's worst is 1.18e-2 (`seg.branches.2.conv.weight`, H100 run of
/// 12-22). A CPU error beyond is a CPU bug, which must not loosen the GPU's
/// check to match.
const GRAD_CAP: f64 = 2.6e-2;

/// How far the GPU's gradient may be from its float64 value, given the
/// CPU's own f32 error `cpu_error` against that value: 1e-3, or twice the
/// CPU's error where that is larger.
fn gradient_tolerance(cpu_error: f64) -> f64 {
    RTOL.max(2.0 * cpu_error)
}

/// The parameter whose gradient is Σ ∂L/∂D over both views' pixels.
const DISP_BIAS: &str = "refine.out.bias";

/// ∂L/∂D of the training loss for both views, concatenated.
fn disp_gradient(m: &DispSegNet, i: &LossInputs, weights: &LossWeights) -> Vec<f64> {
    let out = m.forward(
        &Var::constant(i.left.clone()),
        &Var::constant(i.right.clone()),
    );
    let (loss, _) = total_loss(&out, i, weights).expect("the paper's terms are built-in");
    autograd::grad(
        &loss,
        &loss.value().ones_like(),
        &[&out.left.disp, &out.right.disp],
    )
    .into_iter()
    .flat_map(|g| {
        g.expect("the loss depends on both disparities")
            .to_vec_f64()
    })
    .collect()
}

/// The most f32 rounding can move Σ ∂L/∂D, relative to its exact value:
/// the terms' measured errors Σ|ĝ − g| (plus the f32 rounding of the sum
/// itself, 1e-6 of Σ|ĝ|) over |Σ g|.
fn cancelling_sum_bound(exact: &[f64], f32_terms: &[f64]) -> f64 {
    let term_errors: f64 = exact
        .iter()
        .zip(f32_terms)
        .map(|(g, h)| (g - h).abs())
        .sum();
    let magnitude: f64 = f32_terms.iter().map(|h| h.abs()).sum();
    (term_errors + 1e-6 * magnitude) / exact.iter().sum::<f64>().abs()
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

#[test]
fn tiny_model_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let (cpu, cuda) = (
        DispSegNet::preset(Preset::Tiny, 7),
        DispSegNet::preset(Preset::Tiny, 7),
    );
    randomise_batch_norms(&cpu, 11);
    randomise_batch_norms(&cuda, 11);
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
    randomise_batch_norms(&exact, 11);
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
    let (mut exact_zeros, mut widened, mut measured) = (Vec::new(), Vec::new(), Vec::new());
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
        let (cpu_error, gpu_error) = (rel_error(&ge, &ga), rel_error(&ge, &gb));
        measured.push((name.clone(), cpu_error, gpu_error, rel_error(&ga, &gb)));
    }
    // Every gradient's figures first, the worst on top, so that a failure
    // shows which side is off and by how much.
    measured.sort_by(|a, b| b.2.total_cmp(&a.2));
    for (name, cpu_error, gpu_error, between) in measured.iter().take(8) {
        eprintln!("gradient of {name}: CUDA {gpu_error:.3e}, CPU {cpu_error:.3e} from float64; {between:.3e} apart");
    }
    // The running statistics of the one training forward, before the next.
    for ((name, a), (_, b)) in cpu.named_buffers().iter().zip(cuda.named_buffers()) {
        check(&format!("buffer {name}"), &a.get(), &b.get(), &mut worst);
    }
    // The cancelling sum's terms: CUDA's ∂L/∂D within rounding of float64,
    // and from their errors the most rounding can move their sum. (A second
    // training forward: batch statistics, not the running ones, are used.)
    let exact_terms = disp_gradient(&exact, &in_f64(&host), &weights);
    let (cpu_terms, gpu_terms) = (
        disp_gradient(&cpu, &host, &weights),
        disp_gradient(&cuda, &inputs, &weights),
    );
    let as_tensor = |v: &[f64]| Tensor::from_vec(v.to_vec(), &[v.len()]);
    let terms_error = rel_error(&as_tensor(&exact_terms), &as_tensor(&gpu_terms));
    assert!(
        terms_error <= RTOL,
        "∂L/∂D: CUDA is {terms_error:.3e} from float64 (relative), more than {RTOL:e}"
    );
    let sum_bound = |terms: &[f64]| cancelling_sum_bound(&exact_terms, terms);
    let (cpu_bound, gpu_bound) = (sum_bound(&cpu_terms), sum_bound(&gpu_terms));
    eprintln!(
        "{DISP_BIAS} = Σ ∂L/∂D: cancellation Σ|g| / |Σg| = {:.3e}; ∂L/∂D on CUDA {terms_error:.3e} from float64; rounding bound of the sum CUDA {gpu_bound:.3e}, CPU {cpu_bound:.3e}",
        exact_terms.iter().map(|g| g.abs()).sum::<f64>() / exact_terms.iter().sum::<f64>().abs()
    );
    for (name, cpu_error, gpu_error, between) in &measured {
        if name == DISP_BIAS {
            for (side, error, bound) in [
                ("CPU", cpu_error, cpu_bound),
                ("CUDA", gpu_error, gpu_bound),
            ] {
                assert!(
                    *error <= bound,
                    "gradient of {name}: the {side}'s is {error:.3e} from float64 (relative), more than its terms' rounding allows ({bound:.3e})"
                );
            }
            widened.push(name.clone());
            continue;
        }
        assert!(
            *cpu_error <= GRAD_CAP,
            "gradient of {name}: the CPU's f32 gradient is {cpu_error:.3e} from float64 (relative), more than {GRAD_CAP:e}: a CPU error"
        );
        let tol = gradient_tolerance(*cpu_error);
        assert!(
            gpu_error <= &tol,
            "gradient of {name}: CUDA is {gpu_error:.3e} from float64 (relative), more than {tol:.3e} (1e-3, or twice the CPU's own error {cpu_error:.3e}); CUDA and CPU differ by {between:.3e}"
        );
        if *gpu_error > RTOL || *between > RTOL {
            widened.push(name.clone());
        } else {
            worst = worst.max(*between);
        }
    }

    eprintln!(
        "tiny model on CUDA: worst relative difference {worst:.3e} over outputs, loss, buffers and {} of {} gradients; beyond 1e-3 from float64 or from each other, within twice the CPU's own f32 error or the bound of a cancelling sum: {widened:?}; zero in exact arithmetic, rounding-sized on both sides: {exact_zeros:?}",
        gc.len() - exact_zeros.len() - widened.len(),
        gc.len()
    );
}

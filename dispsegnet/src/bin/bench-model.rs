//! `bench-model`: times the network as `../shared/peers/bench_ref.py` times
//! PyTorch's: inference on one pair at 384×1280 and one Adam training step
//! (forward, the total loss, backward, update) on a 256×512 pair, batch 1.
//! Prints one JSON line per measurement: median seconds and the peak
//! memory: on a GPU, taken from the device's pool; on the CPU, the heap's
//! high-water mark, counted by this program's allocator, and the resident
//! one (`peak_rss_mib`, Linux). The heap's counts faer's per-thread GEMM
//! packing buffers, twice the L3 size the CPU reports for each thread that
//! runs a GEMM (2.8 GiB where the main thread and 2 workers do and 480 MiB
//! is reported), reserved but mostly never touched; the resident peak
//! counts only what was touched.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{anyhow, Result};
use autograd::{no_grad, Var};
use clap::Parser;
use dispsegnet::loss::{total_loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::settings::Precision;
use dispsegnet::train::{parse_size, resources};
use layers::{Adam, Module};
use serde_json::json;
use tensor::{device, heap, DType, Device, Rng, Tensor};

/// The heap's high-water mark, one of the CPU's two peak-memory figures.
#[global_allocator]
static HEAP: heap::CountingAlloc = heap::CountingAlloc;

/// Start a new peak-memory measurement (the device's, or the heap's).
fn reset_peak(dev: Device) -> Result<()> {
    heap::reset_peak();
    device::reset_peak_memory(dev).map_err(|e| anyhow!(e))
}

/// Time DispSegNet's inference and training step.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[arg(long, default_value = "paper")]
    preset: Preset,
    /// cpu, or cuda / cuda:N (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    device: Device,
    /// Inference size HxW.
    #[arg(long, default_value = "384x1280", value_parser = parse_size)]
    infer: (usize, usize),
    /// Training crop HxW.
    #[arg(long, default_value = "256x512", value_parser = parse_size)]
    crop: (usize, usize),
    /// Timed repetitions (the median is printed) after the warm-up ones.
    #[arg(long, default_value_t = 10)]
    reps: usize,
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Skip the inference or the training measurement.
    #[arg(long)]
    no_infer: bool,
    #[arg(long)]
    no_train: bool,
    /// After the timed runs, profile one more of each: time and memory per
    /// op, on stderr (every op waits for the device, so it runs slower).
    #[arg(long)]
    profile: bool,
    /// GPU arithmetic of f32 convolutions: fp32 (strict IEEE, the
    /// default) or tf32 (tensor cores); overrides DISPSEGNET_TF32.
    #[arg(long, value_enum)]
    precision: Option<dispsegnet::settings::Precision>,
}

/// What one measurement saw: the median time, and the peak device memory
/// of the timed runs and of the warm-up ones (where cuDNN searches).
struct Measured {
    median_s: f64,
    peak_mib: f64,
    warmup_peak_mib: f64,
    /// On the CPU, the resident high-water mark of the timed runs.
    peak_rss_mib: Option<f64>,
}

impl Measured {
    /// One JSON line: what was measured, where, and the figures.
    fn print(&self, what: &str, preset: &str, (h, w): (usize, usize), dev: Device) {
        println!(
            "{}",
            json!({"what": what, "preset": preset, "size": format!("{h}x{w}"), "device": dev.to_string(),
                   "precision": Precision::in_effect(dev, DType::F32),
                   "median_s": self.median_s, "peak_mib": self.peak_mib,
                   "warmup_peak_mib": self.warmup_peak_mib, "peak_rss_mib": self.peak_rss_mib})
        );
    }
}

/// Median wall time of `reps` runs of `f` after `warm` untimed ones, each
/// waited for on the device, with the peak memory of each part; then, if
/// asked, one profiled run.
fn measure(args: &Args, warm: usize, what: &str, mut f: impl FnMut()) -> Result<Measured> {
    let dev = args.device;
    let sync = || device::synchronize(dev).map_err(|e| anyhow!(e));
    reset_peak(dev)?;
    for _ in 0..warm {
        f();
    }
    sync()?;
    let warmup_peak_mib = peak_mib(dev)?;
    reset_peak(dev)?;
    let rss = dev == Device::Cpu && resources::reset_peak_rss();
    let mut times = Vec::with_capacity(args.reps);
    for _ in 0..args.reps.max(1) {
        let t = Instant::now();
        f();
        sync()?;
        times.push(t.elapsed().as_secs_f64());
    }
    let peak_mib = peak_mib(dev)?;
    let peak_rss_mib = rss.then(resources::peak_rss_mib).flatten();
    times.sort_by(|a, b| a.total_cmp(b));
    if args.profile {
        autograd::profile::start();
        f();
        sync()?;
        if let Some(report) = autograd::profile::finish() {
            eprintln!("profile of one {what} on {dev}:\n{report}\n");
        }
    }
    Ok(Measured {
        median_s: times[times.len() / 2],
        peak_mib,
        warmup_peak_mib,
        peak_rss_mib,
    })
}

/// The peak since the last `reset_peak`: the device pool's on a GPU, the
/// heap's on the CPU.
fn peak_mib(dev: Device) -> Result<f64> {
    let stats = device::memory_stats(dev).map_err(|e| anyhow!(e))?;
    let bytes = match stats {
        Some(s) => s.peak_used_bytes,
        None => heap::peak_bytes() as u64,
    };
    Ok(bytes as f64 / (1u64 << 20) as f64)
}

/// A 1×3×H×W image in [−1, 1) on `dev`.
fn image(h: usize, w: usize, rng: &mut Rng, dev: Device) -> Tensor {
    Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F32, rng).to_device(dev)
}

/// Random class labels 0..19, as the peer draws them.
fn labels(h: usize, w: usize, rng: &mut Rng) -> Tensor {
    let v: Vec<f32> = (0..h * w)
        .map(|_| (rng.next_f64() * 19.0).floor() as f32)
        .collect();
    Tensor::from_vec(v, &[1, h, w])
}

fn run(args: &Args) -> Result<()> {
    if let Some(p) = args.precision {
        p.apply();
    }
    let dev = args.device;
    device::check_available(dev).map_err(|e| anyhow!("--device {dev}: {e}"))?;
    let model = DispSegNet::preset(args.preset, 0);
    model.to_device(dev);
    let preset = format!("{:?}", args.preset).to_lowercase();
    println!(
        "{}",
        json!({"what": "params", "preset": preset, "n": model.num_params()})
    );
    let mut rng = Rng::new(0);

    if !args.no_infer {
        let (h, w) = args.infer;
        model.eval();
        let (l, r) = (image(h, w, &mut rng, dev), image(h, w, &mut rng, dev));
        let m = measure(args, args.warmup, "inference", || {
            no_grad(|| drop(model.forward(&Var::constant(l.clone()), &Var::constant(r.clone()))));
        })?;
        m.print("infer", &preset, (h, w), dev);
    }

    if !args.no_train {
        let (h, w) = args.crop;
        model.train();
        let mut adam = Adam::new(model.named_params(), 1e-4);
        let inputs = LossInputs {
            left: image(h, w, &mut rng, dev),
            right: image(h, w, &mut rng, dev),
            labels: Some(labels(h, w, &mut rng).to_device(dev)),
        };
        let weights = LossWeights::default();
        let m = measure(args, args.warmup.min(2), "training step", || {
            adam.zero_grad();
            let out = model.forward(
                &Var::constant(inputs.left.clone()),
                &Var::constant(inputs.right.clone()),
            );
            let (loss, _) =
                total_loss(&out, &inputs, &weights).expect("the paper's terms are built-in");
            drop(out);
            loss.backward().expect("the loss depends on the parameters");
            adam.step();
        })?;
        m.print("train_step", &preset, (h, w), dev);
    }
    Ok(())
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

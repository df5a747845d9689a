//! A gradient penalty in DispSegNet's training loop: a loss term built
//! from the gradient of another loss, through `autograd::grad_vars` with
//! `create_graph` (the gradient is itself a graph, differentiated by the
//! training step's backward pass).
//!
//! The term (`term.rs`) is the squared norm of the photometric loss's
//! gradient with respect to the refined disparity, per view. What the
//! example does:
//! 1. gradgradchecks the photometric loss into the disparity (its second
//!    derivative, which the penalty's gradient is made of) and gradchecks
//!    the penalty term itself into both disparities, in float64, full
//!    Jacobian, by the strict rule, and prints both reports;
//! 2. trains the default run (`train` with no flags) for `--steps` with
//!    the term added through `dispsegnet::loss::LossTerm` and
//!    `train_with`: logged in `log.jsonl`, on the progress bar and in
//!    `curves.png`, recorded in the checkpoints.
//!
//! ```text
//! cargo run --release -p dispsegnet --example gradient_penalty -- --steps 3 --synth-count 10 --out target/gp-ci
//! ```
//!
//! The graph-building rule of the warp uses a CPU kernel (the warp's slope
//! along the disparity): on CUDA the term panics naming `warp_slope`.
//! docs/custom-loss.md shows the term and what the example printed.

mod term;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use autograd::{gradcheck_named, gradgradcheck_named, GradcheckOptions, Var};
use clap::Parser;
use dispsegnet::loss::{photometric, Loss, LossCache, LossInputs, LossTerm};
use dispsegnet::model::Outputs;
use dispsegnet::train::{train_with, Progress, TrainConfig};
use tensor::{DType, Rng, Tensor};
use term::GradientPenalty;

#[derive(Parser, Debug)]
#[command(
    about = "Train the default run with a gradient-penalty term added (the photometric loss's gradient into the disparity, squared)"
)]
struct Args {
    /// Training steps (the default run's 1600 by default).
    #[arg(long, default_value_t = TrainConfig::default().steps)]
    steps: u64,
    /// Output folder of the run.
    #[arg(long, default_value = "runs/gradient-penalty")]
    out: PathBuf,
    /// The term's weight in the total loss.
    #[arg(long, default_value_t = 0.01)]
    weight: f64,
    /// Generated pairs (one fifth are the validation pairs).
    #[arg(long, default_value_t = TrainConfig::default().synth_count)]
    synth_count: usize,
    /// Where the generated pairs are kept (shared with `train`'s).
    #[arg(long, default_value = "runs/data")]
    synth_dir: PathBuf,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// A random 6×10 pair and its two disparities (float64), some samples
/// pushed off the image.
fn pair() -> (LossInputs, [(&'static str, Tensor); 2]) {
    let mut rng = Rng::new(11);
    let mut rand =
        |shape: &[usize], lo, hi| Tensor::rand_uniform(shape, lo, hi, DType::F64, &mut rng);
    let batch = LossInputs {
        left: rand(&[1, 3, 6, 10], -1.0, 1.0),
        right: rand(&[1, 3, 6, 10], -1.0, 1.0),
        labels: None,
    };
    let disps = [
        ("disp.left", rand(&[1, 1, 6, 10], 0.3, 2.7)),
        ("disp.right", rand(&[1, 1, 6, 10], 0.3, 2.7)),
    ];
    (batch, disps)
}

/// Step 1: the second derivative the penalty differentiates, and the
/// penalty's own gradient.
fn check_gradients(term: &GradientPenalty) -> Result<()> {
    let (batch, disps) = pair();
    let opts = GradcheckOptions::strict();
    let left = Var::constant(batch.left.clone());
    let right = Var::constant(batch.right.clone());
    let second = gradgradcheck_named(
        |v| photometric(&left, &right.warp(&v[0], -1.0)),
        &disps[..1],
        &opts,
    );
    match second {
        Ok(report) => {
            println!("gradgradcheck of the photometric loss (left view) into disp.left:\n{report}")
        }
        Err(e) => bail!("gradgradcheck of the photometric loss: {e}"),
    }
    let first = gradcheck_named(
        |v| {
            term.compute(
                &Outputs::from_disparities(&v[0], &v[1]),
                &batch,
                &mut LossCache::default(),
            )
        },
        &disps,
        &opts,
    );
    match first {
        Ok(report) => {
            println!(
                "gradcheck of '{}' into the two disparities it reads:\n{report}",
                term.name()
            );
            Ok(())
        }
        Err(e) => bail!("gradcheck of '{}': {e}", term.name()),
    }
}

/// The term's value at the last step record of a run's log.
fn last_logged(out: &Path, name: &str) -> Result<f64> {
    let path = out.join("log.jsonl");
    let log = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
    log.lines()
        .rev()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find_map(|r| r.get("terms")?.get(name)?.as_f64())
        .with_context(|| format!("{}: no step logs the term '{name}'", path.display()))
}

fn run(args: &Args) -> Result<()> {
    let term = GradientPenalty;
    check_gradients(&term)?;
    let cfg = TrainConfig {
        steps: args.steps,
        out: args.out.clone(),
        synth_count: args.synth_count,
        synth_dir: args.synth_dir.clone(),
        ..Default::default()
    };
    let progress = if args.quiet {
        Progress::Quiet
    } else {
        Progress::Bar
    };
    let extra = Loss::default().with(term, args.weight)?;
    let summary = train_with(&cfg, None, progress, &extra)?;
    let logged = last_logged(&cfg.out, "gradient_penalty")?;
    println!(
        "default + gradient_penalty (weight {}): {} steps in {:.0} s; log.jsonl's last step has gradient_penalty = {logged:.4}; curves.png in {}",
        args.weight,
        summary.steps,
        summary.seconds,
        cfg.out.display()
    );
    let pct = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{:.2} %", 100.0 * v));
    println!(
        "validation ({} pairs): D1-all {}, EPE {}",
        summary.validation_pairs,
        pct(summary.d1_all),
        summary.epe.map_or("n/a".into(), |v| format!("{v:.3} px"))
    );
    Ok(())
}

fn main() -> ExitCode {
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

//! A census-transform photometric term in DispSegNet's real training loop.
//!
//! The term is the soft ternary census loss of the unsupervised flow and
//! stereo literature (Meister, Hur and Roth, "UnFlow", AAAI 2018): each
//! pixel's 7×7 neighbourhood in grey levels (0–255) coded as
//! (n − c)/√(0.81 + (n − c)²), the codes of an image and of its
//! reconstruction from the other view compared per neighbour by
//! δ²/(0.1 + δ²), summed over the 48 neighbours and passed through the
//! robust (x² + 0.001²)^0.45. It is insensitive to the brightness and
//! contrast changes between the views that the photometric L1 penalises.
//!
//! What the example does, as a researcher would:
//! 1. gradchecks the term in float64 against central differences (the
//!    full Jacobian, into both disparities it reads) and prints the check;
//! 2. trains the default run (`train` with no flags) with the term added
//!    through `dispsegnet::loss::LossTerm` and `train_with` — the term is
//!    logged in `log.jsonl`, shown on the progress bar and in `curves.png`,
//!    recorded in the checkpoints;
//! 3. validates, and prints D1 beside the default run's (trained here too,
//!    unless `--baseline` names the `summary.json` of one).
//!
//! ```text
//! cargo run --release -p dispsegnet --example census_loss
//! cargo run --release -p dispsegnet --example census_loss -- --steps 3 --synth-count 10 --out target/census-ci
//! ```
//!
//! docs/custom-loss.md gives what the full run showed.

mod term;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use autograd::{gradcheck_named, GradcheckOptions};
use clap::Parser;
use dispsegnet::loss::{Loss, LossCache, LossInputs, LossTerm};
use dispsegnet::model::Outputs;
use dispsegnet::train::{train_with, Progress, Summary, TrainConfig};
use tensor::{DType, Rng, Tensor};
use term::Census;

#[derive(Parser, Debug)]
#[command(about = "Train the default run with a census photometric term added, and compare D1")]
struct Args {
    /// Training steps of each run (the default run's 1600 by default).
    #[arg(long, default_value_t = TrainConfig::default().steps)]
    steps: u64,
    /// Output folder: census/ (the run with the term) and default/ (without).
    #[arg(long, default_value = "runs/census")]
    out: PathBuf,
    /// The census term's weight in the total loss.
    #[arg(long, default_value_t = 0.01)]
    weight: f64,
    /// Generated pairs (one fifth are the validation pairs).
    #[arg(long, default_value_t = TrainConfig::default().synth_count)]
    synth_count: usize,
    /// Where the generated pairs are kept (shared with `train`'s).
    #[arg(long, default_value = "runs/data")]
    synth_dir: PathBuf,
    /// The summary.json of a default run trained before with these
    /// settings: compare with it instead of training one here.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Step 1: the term's gradient into the two disparities, full Jacobian, in
/// float64, by the strict (scale-free) rule, on a random 12×16 pair (disparities
/// away from whole pixels, where the warp's bilinear weights switch).
fn check_gradient(term: &Census) -> Result<()> {
    let mut rng = Rng::new(7);
    let mut rand =
        |shape: &[usize], lo, hi| Tensor::rand_uniform(shape, lo, hi, DType::F64, &mut rng);
    let batch = LossInputs {
        left: rand(&[1, 3, 12, 16], -1.0, 1.0),
        right: rand(&[1, 3, 12, 16], -1.0, 1.0),
        labels: None,
    };
    let disps = [
        ("disp.left", rand(&[1, 1, 12, 16], 0.3, 2.7)),
        ("disp.right", rand(&[1, 1, 12, 16], 0.3, 2.7)),
    ];
    let result = gradcheck_named(
        |v| {
            term.compute(
                &Outputs::from_disparities(&v[0], &v[1]),
                &batch,
                &mut LossCache::default(),
            )
        },
        &disps,
        &GradcheckOptions::strict(),
    );
    match result {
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

fn config(args: &Args, run: &str) -> TrainConfig {
    TrainConfig {
        steps: args.steps,
        out: args.out.join(run),
        synth_count: args.synth_count,
        synth_dir: args.synth_dir.clone(),
        ..Default::default()
    }
}

/// D1-all, D1-noc, EPE and mIoU of a run's `summary.json`.
fn figures(summary: &Path) -> Result<[Option<f64>; 4]> {
    let text = std::fs::read_to_string(summary)
        .with_context(|| format!("--baseline {}: cannot read", summary.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("--baseline {}: not a summary.json", summary.display()))?;
    Ok(["d1_all", "d1_noc", "epe", "miou"].map(|k| v.get(k).and_then(|x| x.as_f64())))
}

fn of(s: &Summary) -> [Option<f64>; 4] {
    [s.d1_all, s.d1_noc, s.epe, s.miou]
}

/// The census values of the last step record of a run's log.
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
    let census = Census { radius: 3 };
    check_gradient(&census)?;

    let progress = || {
        if args.quiet {
            Progress::Quiet
        } else {
            Progress::Bar
        }
    };
    let extra = Loss::default().with(census, args.weight)?;
    let cfg = config(args, "census");
    let with = train_with(&cfg, None, progress(), &extra)?;
    let logged = last_logged(&cfg.out, "census")?;
    println!(
        "default + census (weight {}): {} steps in {:.0} s; log.jsonl's last step has census = {logged:.4}; curves.png in {}",
        args.weight,
        with.steps,
        with.seconds,
        cfg.out.display()
    );
    let without = match &args.baseline {
        Some(p) => figures(p)?,
        None => of(&train_with(
            &config(args, "default"),
            None,
            progress(),
            &Loss::default(),
        )?),
    };

    let pct = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{:.2} %", 100.0 * v));
    let px = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.3} px"));
    println!(
        "\n{:<18} {:>9} {:>9} {:>10} {:>9}",
        "", "D1-all", "D1-noc", "EPE", "mIoU"
    );
    for (name, f) in [("default", without), ("default + census", of(&with))] {
        println!(
            "{name:<18} {:>9} {:>9} {:>10} {:>9}",
            pct(f[0]),
            pct(f[1]),
            px(f[2]),
            pct(f[3])
        );
    }
    println!("({} validation pairs)", with.validation_pairs);
    Ok(())
}

fn main() -> ExitCode {
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

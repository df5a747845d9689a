//! `eval`: D1-all, D1-noc, EPE, bad-2.0 and mIoU of a trained network over
//! a data set, with and without post-processing, and D1 within each
//! semantic class; printed as a table and written as JSON.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dispsegnet::data::{open_dataset, Split};
use dispsegnet::evaluate::{evaluate, DisparityFigures, EvalReport};
use dispsegnet::model::Preset;
use dispsegnet::train::{data_root, parse_size, DataSource, TrainConfig};
use dispsegnet::weights::load_model;
use indicatif::{ProgressBar, ProgressStyle};

/// Evaluate a DispSegNet checkpoint on a data set in KITTI or Cityscapes layout.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Checkpoint written by `train`, or a PyTorch state_dict as safetensors.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The data, as `train --data` takes it: synthetic (the set `train`
    /// generates, made if missing), kitti:PATH or cityscapes:PATH; or a
    /// folder whose layout is guessed (KITTI, or a Cityscapes root).
    #[arg(long, value_parser = parse_data)]
    data: DataSource,
    /// With --data synthetic: the seed of the generated set (`train --seed`,
    /// or `--data-seed` where given).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// With --data synthetic: where generated sets are kept.
    #[arg(long, default_value = "runs/data")]
    synth_dir: PathBuf,
    /// With --data synthetic: the set's pair count and size (`train`'s
    /// --synth-count and --synth-size).
    #[arg(long, default_value_t = TrainConfig::default().synth_count)]
    synth_count: usize,
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    synth_size: (usize, usize),
    /// Which pairs: val (KITTI layout: the last fifth; Cityscapes: its val
    /// folder), train (the rest; Cityscapes: train), or all (both).
    #[arg(long, default_value = "val")]
    split: Split,
    /// Preset, for a state_dict without metadata (default: from the file).
    #[arg(long)]
    preset: Option<Preset>,
    /// Evaluate at most this many pairs.
    #[arg(long)]
    limit: Option<usize>,
    /// Where to write the figures as JSON.
    #[arg(long, default_value = "eval.json")]
    out: PathBuf,
    /// GPU arithmetic of f32 convolutions: fp32 (strict IEEE, the
    /// default) or tf32 (tensor cores); overrides DISPSEGNET_TF32.
    #[arg(long, value_enum)]
    precision: Option<dispsegnet::settings::Precision>,
}

/// `train --data`'s forms, or a plain folder (its layout guessed).
fn parse_data(s: &str) -> Result<DataSource, dispsegnet::Error> {
    if s == "synthetic" || s.starts_with("kitti:") || s.starts_with("cityscapes:") {
        s.parse()
    } else if std::path::Path::new(s).join("leftImg8bit").is_dir() {
        Ok(DataSource::Cityscapes(s.into()))
    } else {
        Ok(DataSource::Kitti(s.into()))
    }
}

fn pct(v: Option<f64>) -> String {
    v.map_or("—".into(), |v| format!("{:.2}%", 100.0 * v))
}

fn row(name: &str, f: &DisparityFigures) -> String {
    format!(
        "{name:<18} {:>9} {:>9} {:>9} {:>9}",
        pct(f.d1_all),
        pct(f.d1_noc),
        f.epe.map_or("—".into(), |e| format!("{e:.3}")),
        pct(f.bad2)
    )
}

fn print_report(r: &EvalReport) {
    println!("{} pairs from {}", r.pairs, r.data);
    if !r.has_disparity {
        println!("this data set has no disparity ground truth: no disparity figures");
    } else {
        println!(
            "{:<18} {:>9} {:>9} {:>9} {:>9}",
            "", "D1-all", "D1-noc", "EPE px", "bad-2.0"
        );
        println!("{}", row("raw", &r.raw));
        if let Some(p) = &r.postprocessed {
            println!("{}", row("post-processed", p));
        }
    }
    if r.d1_fg.is_some() || r.d1_bg.is_some() {
        println!(
            "D1-all on foreground (Cityscapes things) {}, on background {} (raw)",
            pct(r.d1_fg),
            pct(r.d1_bg)
        );
    }
    if r.has_labels {
        println!("mean IoU (19 classes): {}", pct(r.miou));
    } else {
        println!("this data set has no labels: no segmentation figures");
    }
    if !r.per_class.is_empty() {
        println!("\nD1 within each class (raw):");
        for c in &r.per_class {
            println!("  {:<14} {:>9}  ({} px)", c.class, pct(c.d1), c.pixels);
        }
    }
}

/// The folder a file is to be written into must exist (checked before the
/// work, not after it).
fn check_parent(path: &std::path::Path, flag: &str) -> Result<()> {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() && !d.is_dir() => bail!(
            "{flag} {}: the folder {} does not exist",
            path.display(),
            d.display()
        ),
        _ => Ok(()),
    }
}

fn run(args: &Args) -> Result<()> {
    if let Some(p) = args.precision {
        p.apply();
    }
    if args.out.is_dir() {
        bail!(
            "--out {}: is a folder; give a file name for the JSON",
            args.out.display()
        );
    }
    check_parent(&args.out, "--out")?;
    if args.limit == Some(0) {
        bail!("--limit 0: nothing to evaluate");
    }
    let model = load_model(&args.checkpoint, args.preset)?;
    let root = data_root(
        &TrainConfig {
            data: args.data.clone(),
            seed: args.seed,
            synth_dir: args.synth_dir.clone(),
            synth_count: args.synth_count,
            synth_size: args.synth_size,
            ..TrainConfig::default()
        },
        false,
    )?;
    let ds = open_dataset(&root, args.split)?;
    if ds.is_empty() {
        bail!(
            "{}: --split {} holds no pairs (try --split all)",
            root.display(),
            args.split.name()
        );
    }
    let n = args.limit.map_or(ds.len(), |l| l.min(ds.len()));
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("evaluating {bar:30} {pos}/{len} [{elapsed}<{eta}]")
            .expect("valid template"),
    );
    let report = evaluate(&model, ds.as_ref(), 0..n, true, |_, _| {
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    print_report(&report);
    let json = serde_json::to_string_pretty(&report)?;
    layers::write_atomic(&args.out, json.as_bytes()).with_context(|| "writing the figures")?;
    println!("\nfigures written to {}", args.out.display());
    Ok(())
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

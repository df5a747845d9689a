//! `eval`: D1-all, D1-noc, EPE (Middlebury's avgerr), bad-1.0, bad-2.0,
//! bad-4.0 and mIoU of a trained network over a data set, with and without
//! post-processing, and D1 within each semantic class; printed as a table
//! and written as JSON. With `--predicted DIR` it scores disparity maps
//! written by another method (SGBM, say) under the same rules instead.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dispsegnet::cli::{PairsFlags, RunFlags};
use dispsegnet::data::pfm::read_pfm;
use dispsegnet::data::png_io::read_disparity;
use dispsegnet::data::{Dataset, Split};
use dispsegnet::evaluate::{evaluate, DisparityFigures, EvalReport};
use dispsegnet::metrics::StereoMetrics;
use dispsegnet::model::Preset;
use dispsegnet::train::{data_root, open_split, parse_size, DataSource, TrainConfig};
use indicatif::{ProgressBar, ProgressStyle};
use tensor::Tensor;

/// Evaluate a DispSegNet checkpoint (or another method's disparity maps) on
/// a data set: KITTI or Cityscapes layout, or a folder of one's own pairs.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["checkpoint", "predicted"])))]
struct Args {
    /// Checkpoint written by `train`, or a PyTorch state_dict as safetensors.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Instead of a checkpoint: score the disparity maps in this folder,
    /// one per pair named after it (NAME.pfm, NAME.png as KITTI's 16-bit,
    /// or NAME/disparity.pfm as `infer --data` writes), at the pairs' size. A non-finite value (PFM +inf: no
    /// estimate) counts wrong, as Middlebury's SDK counts an unfilled pixel.
    #[arg(long, value_name = "DIR")]
    predicted: Option<PathBuf>,
    /// The data, as `train --data` takes it: synthetic (the set `train`
    /// generates, made if missing), kitti:PATH, cityscapes:PATH or
    /// pairs:PATH; or a folder whose layout is guessed (KITTI, or a
    /// Cityscapes root).
    #[arg(long, value_parser = parse_data)]
    data: DataSource,
    #[command(flatten)]
    pairs: PairsFlags,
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
    #[command(flatten)]
    run: RunFlags,
}

/// `train --data`'s forms, or a plain folder (its layout guessed).
fn parse_data(s: &str) -> Result<DataSource, dispsegnet::Error> {
    let forms = ["kitti:", "cityscapes:", "pairs:"];
    if s == "synthetic" || forms.iter().any(|f| s.starts_with(f)) {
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
        "{name:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        pct(f.d1_all),
        pct(f.d1_noc),
        f.epe.map_or("—".into(), |e| format!("{e:.3}")),
        pct(f.bad1),
        pct(f.bad2),
        pct(f.bad4)
    )
}

fn print_report(r: &EvalReport) {
    println!("{} pairs from {}", r.pairs, r.data);
    if !r.has_disparity {
        println!("this data set has no disparity ground truth: no disparity figures");
    } else {
        println!(
            "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "", "D1-all", "D1-noc", "EPE px", "bad-1.0", "bad-2.0", "bad-4.0"
        );
        println!("{}", row("raw", &r.raw));
        if r.raw.non_finite > 0 {
            println!(
                "{:<18} {} of {} pixels with ground truth have no finite estimate: counted wrong, left out of the EPE",
                "", r.raw.non_finite, r.raw.pixels
            );
        }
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

/// The figures of the disparity maps in `dir` against the ground truth
/// of the first `n` pairs of `ds`.
fn score_predicted(dir: &Path, ds: &dyn Dataset, n: usize, tick: &dyn Fn()) -> Result<EvalReport> {
    if !dir.is_dir() {
        bail!("--predicted {}: not a folder", dir.display());
    }
    let mut metrics = StereoMetrics::default();
    let mut report = EvalReport {
        data: format!("{} (disparity maps from {})", ds.source(), dir.display()),
        ..EvalReport::default()
    };
    for i in 0..n {
        let s = ds.get(i)?;
        let Some(gt) = &s.disp_occ else {
            continue;
        };
        let candidates = [
            dir.join(format!("{}.pfm", s.name)),
            dir.join(format!("{}.png", s.name)),
            dir.join(&s.name).join("disparity.pfm"),
        ];
        let path = candidates.iter().find(|p| p.is_file()).with_context(|| {
            format!(
                "--predicted {}: no {n}.pfm, {n}.png or {n}/disparity.pfm (infer --data) for pair {n}",
                dir.display(),
                n = s.name
            )
        })?;
        // A PNG's 0 (KITTI's "no value") is no estimate, as PFM's +inf.
        let d = if path.extension().is_some_and(|e| e == "pfm") {
            let (d, channels) = read_pfm(path)?;
            if channels != 1 {
                bail!(
                    "{}: a three-channel PFM; a disparity map has one",
                    path.display()
                );
            }
            d
        } else {
            let mut d = read_disparity(path)?;
            d.data
                .iter_mut()
                .filter(|v| **v == 0.0)
                .for_each(|v| *v = f32::NAN);
            d
        };
        if (d.width, d.height) != (s.width, s.height) {
            bail!(
                "{}: disparity of {}x{} (WxH) for pair {} of {}x{}",
                path.display(),
                d.width,
                d.height,
                s.name,
                s.width,
                s.height
            );
        }
        let shape = [1, 1, s.height, s.width];
        let noc = s
            .disp_noc
            .as_ref()
            .map(|v| Tensor::from_vec(v.clone(), &shape));
        metrics.add(
            &Tensor::from_vec(d.data, &shape),
            &Tensor::from_vec(gt.clone(), &shape),
            noc.as_ref(),
        );
        report.has_disparity = true;
        report.pairs += 1;
        tick();
    }
    report.raw = DisparityFigures::from_metrics(&metrics);
    Ok(report)
}

fn run(args: &Args) -> Result<()> {
    args.run.apply()?;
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
    let cfg = TrainConfig {
        data: args.pairs.apply(args.data.clone())?,
        seed: args.seed,
        synth_dir: args.synth_dir.clone(),
        synth_count: args.synth_count,
        synth_size: args.synth_size,
        ..TrainConfig::default()
    };
    let root = data_root(&cfg, false)?;
    let ds = open_split(&cfg, args.split, false)?;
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
    let report = match (&args.checkpoint, &args.predicted) {
        (Some(checkpoint), _) => {
            let model = args.run.load_model(checkpoint, args.preset)?;
            evaluate(&model, ds.as_ref(), 0..n, true, |_, _| {
                bar.inc(1);
                Ok(())
            })?
        }
        (None, Some(dir)) => score_predicted(dir, ds.as_ref(), n, &|| bar.inc(1))?,
        (None, None) => unreachable!("clap requires --checkpoint or --predicted"),
    };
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

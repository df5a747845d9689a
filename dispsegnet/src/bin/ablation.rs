//! `ablation`: the paper's loss-ablation table with one command. Trains
//! the six rows (same data, crop, steps and seeds for every row),
//! evaluates each on the validation split, and writes `ablation.md`,
//! `ablation.json` and `ablation.png` into `--out`. Each run has its own
//! folder there: a killed ablation, started again, skips the finished runs
//! and resumes a half-done one from its newest checkpoint.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use dispsegnet::ablation::{markdown, write_chart, Row, RunFigures, ROWS};
use dispsegnet::loss::Loss;
use dispsegnet::model::Preset;
use dispsegnet::train::{checkpoints, parse_size, train_with, DataSource, Progress, TrainConfig};
use indicatif::{ProgressBar, ProgressStyle};
use tensor::Device;

/// Train and evaluate the six rows of the paper's loss-ablation table.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Training data: synthetic, kitti:PATH or cityscapes:PATH.
    #[arg(long, default_value = "synthetic")]
    data: DataSource,
    /// How many seeds each row is trained with (seeds first-seed, first-seed + 1, …).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Training steps of every run.
    #[arg(long, default_value_t = TrainConfig::default().steps)]
    steps: u64,
    /// Random crop of each training pair, HxW.
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    crop: (usize, usize),
    #[arg(long, default_value = "tiny")]
    preset: Preset,
    /// cpu, or cuda / cuda:N (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    device: Device,
    /// Folder of the runs and the tables.
    #[arg(long, default_value = "runs/ablation")]
    out: PathBuf,
    /// Where generated data sets are kept (one per seed).
    #[arg(long, default_value = "runs/data")]
    synth_dir: PathBuf,
    /// Generated sets: pairs per seed and their size HxW.
    #[arg(long, default_value_t = TrainConfig::default().synth_count)]
    synth_count: usize,
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    synth_size: (usize, usize),
}

impl Args {
    fn run_config(&self, row: &Row, seed: u64) -> TrainConfig {
        TrainConfig {
            preset: self.preset,
            data: self.data.clone(),
            synth_dir: self.synth_dir.clone(),
            synth_count: self.synth_count,
            synth_size: self.synth_size,
            crop: self.crop,
            steps: self.steps,
            seed,
            out: self.out.join(row.folder(seed)),
            // Only the final validation (over every validation pair) counts.
            validate_every: self.steps,
            keep_checkpoints: 1,
            losses: row.loss_set(),
            device: self.device,
            ..TrainConfig::default()
        }
    }

    fn data_name(&self) -> String {
        match &self.data {
            DataSource::Synthetic => format!(
                "generated scenes ({} pairs of {}x{} a seed)",
                self.synth_count, self.synth_size.0, self.synth_size.1
            ),
            DataSource::Kitti(p) => format!("KITTI layout at {}", p.display()),
            DataSource::Cityscapes(p) => format!("Cityscapes at {}", p.display()),
        }
    }
}

/// Whether the run folder holds a finished run (`train` wrote its summary)
/// of these settings. A finished run of other settings (another --steps,
/// --data, --crop, preset, or an earlier table's terms) is refused rather
/// than mixed into this table.
fn finished(cfg: &TrainConfig) -> Result<bool> {
    let dir = &cfg.out;
    if !(dir.join("summary.json").is_file() && dir.join("validation.json").is_file()) {
        return Ok(false);
    }
    let newest = checkpoints::list(dir).pop().map(|(_, p)| p);
    let saved = newest
        .as_deref()
        .and_then(|p| layers::checkpoint::Checkpoint::read(p).ok())
        .and_then(|c| c.metadata().get(checkpoints::CONFIG_KEY).cloned())
        .and_then(|c| serde_json::from_str::<serde_json::Value>(&c).ok());
    let now = serde_json::to_value(cfg)?;
    let differs: Vec<&str> = [
        "steps",
        "data",
        "crop",
        "preset",
        "losses",
        "seed",
        "synth_count",
        "synth_size",
    ]
    .into_iter()
    .filter(|k| saved.as_ref().is_none_or(|s| s.get(*k) != now.get(*k)))
    .collect();
    if !differs.is_empty() {
        anyhow::bail!(
            "{}: holds a finished run with other settings ({}) than this ablation's; give another --out",
            dir.display(),
            differs.join(", ")
        );
    }
    Ok(true)
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

fn run(args: &Args) -> Result<()> {
    if args.seeds == 0 {
        anyhow::bail!("--seeds 0: at least one seed");
    }
    tensor::device::check_available(args.device)
        .map_err(|e| anyhow::anyhow!("--device {}: {e}", args.device))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}: cannot create", args.out.display()))?;
    let last = args.first_seed.checked_add(args.seeds).with_context(|| {
        format!(
            "--first-seed {} --seeds {}: too large",
            args.first_seed, args.seeds
        )
    })?;
    let seeds: Vec<u64> = (args.first_seed..last).collect();
    let plan: Vec<(&Row, u64)> = seeds
        .iter()
        .flat_map(|&s| ROWS.iter().map(move |r| (r, s)))
        .collect();
    let total = plan.len() as u64 * args.steps;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:25} [{elapsed_precise}<{eta_precise}]")
            .expect("valid template"),
    );
    let started = Instant::now();
    let mut runs = Vec::new();
    for (k, &(row, seed)) in plan.iter().enumerate() {
        let cfg = args.run_config(row, seed);
        let done_before = k as u64 * args.steps;
        if !finished(&cfg)? {
            let resume = checkpoints::list(&cfg.out).pop().map(|(_, p)| p);
            let label = format!(
                "run {} of {}: row {} seed {seed}",
                k + 1,
                plan.len(),
                row.number
            );
            bar.set_message(format!("{label} step {}/{}", 0, args.steps));
            bar.set_position(done_before);
            let on_step = |step: u64| {
                bar.set_message(format!("{label} step {step}/{}", args.steps));
                bar.set_position(done_before + step);
            };
            train_with(
                &cfg,
                resume.as_deref(),
                Progress::Steps(&on_step),
                &Loss::default(),
            )
            .with_context(|| format!("row {} seed {seed} ({})", row.number, cfg.out.display()))?;
        }
        bar.set_position(done_before + args.steps);
        let figures = RunFigures::read(&cfg.out, row, seed)?;
        let pct = |v: Option<f64>| v.map_or("—".into(), |v| format!("{:.2}%", 100.0 * v));
        bar.println(format!(
            "row {} seed {seed}: D1-all {}, D1-noc {}",
            row.number,
            pct(figures.d1_all),
            pct(figures.d1_noc)
        ));
        runs.push(figures);
    }
    bar.finish_and_clear();
    let md = markdown(&runs, &seeds, &args.data_name(), args.steps);
    let write = |name: &str, bytes: &[u8]| {
        layers::write_atomic(&args.out.join(name), bytes).with_context(|| format!("writing {name}"))
    };
    write("ablation.md", md.as_bytes())?;
    write(
        "ablation.json",
        serde_json::to_string_pretty(&runs)?.as_bytes(),
    )?;
    write_chart(&runs, &args.out.join("ablation.png"))?;
    println!("{md}");
    println!(
        "{} runs in {:.0} s; tables in {}",
        runs.len(),
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

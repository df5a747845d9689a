//! `ablation`: the paper's loss-ablation table with one command. Trains
//! the rows (same data, crop, steps and seeds for every row), measures each
//! on the validation pairs, and writes `ablation.md` (the paired
//! comparisons of rows first), `ablation.json` (every run) and
//! `ablation.png` into `--out`. Each run has its own folder there: a
//! killed ablation, started again, skips the finished runs and resumes a
//! half-done one from its newest checkpoint; a folder of other settings is
//! refused. Several `ablation` processes may share one `--out` when their
//! runs (rows × seeds) are disjoint; a last one over all of them then only
//! reads the finished runs and writes the whole table.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dispsegnet::ablation::report::{markdown, write_chart, Setup};
use dispsegnet::ablation::runs::{self, generated_pairs, validation_set, ValidationSet};
use dispsegnet::ablation::{Row, RunFigures, Seeds, Varied};
use dispsegnet::cli::PairsFlags;
use dispsegnet::model::Preset;
use dispsegnet::settings::Precision;
use dispsegnet::train::{data_root, parse_size, DataSource, Progress, TrainConfig, WeightConfig};
use indicatif::{ProgressBar, ProgressStyle};
use tensor::Device;

/// Train and evaluate the rows of the paper's loss-ablation table.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Training data: synthetic, kitti:PATH, cityscapes:PATH or pairs:PATH
    /// (a folder of one's own pairs: docs/real-pairs.md).
    #[arg(long, default_value = "synthetic")]
    data: DataSource,
    #[command(flatten)]
    pairs: PairsFlags,
    /// The rows of the table to train, e.g. 2,4,6 (default: all six).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6")]
    rows: Vec<usize>,
    /// How many seeds each row is trained with (seeds first-seed,
    /// first-seed + 1, …). Seed s sets both the scene set and the
    /// initialisation unless --data-seed or --init-seed holds one.
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// Hold the scene set at this seed: the seeds vary the initialisation only.
    #[arg(long, conflicts_with = "init_seed")]
    data_seed: Option<u64>,
    /// Hold the initialisation at this seed: the seeds vary the scene set only.
    #[arg(long)]
    init_seed: Option<u64>,
    /// Training steps of every run.
    #[arg(long, default_value_t = TrainConfig::default().steps)]
    steps: u64,
    /// Random crop of each training pair, HxW.
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    crop: (usize, usize),
    #[arg(long, default_value = "tiny")]
    preset: Preset,
    /// The weight of L_s within the refined stage (SPEC §4: 0.005); rows
    /// without ref.s do not use it.
    #[arg(long, default_value_t = WeightConfig::default().ref_smoothness)]
    w_ref_smoothness: f64,
    /// cpu, or cuda / cuda:N (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    device: Device,
    /// GPU arithmetic of f32 convolutions: fp32 (strict IEEE, the default)
    /// or tf32 (tensor cores); overrides DISPSEGNET_TF32.
    #[arg(long, value_enum)]
    precision: Option<Precision>,
    /// Runs trained at once (CPU only), each on its own --threads threads.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Threads of each run (default: the cores over --jobs).
    #[arg(long)]
    threads: Option<usize>,
    /// Folder of the runs and the tables.
    #[arg(long, default_value = "runs/ablation")]
    out: PathBuf,
    /// Where generated data sets are kept (one per scene seed).
    #[arg(long, default_value = "runs/data")]
    synth_dir: PathBuf,
    /// Generated sets: pairs per scene seed and their size HxW.
    #[arg(long, default_value_t = TrainConfig::default().synth_count)]
    synth_count: usize,
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    synth_size: (usize, usize),
    /// Generated sets: measure every run on this many pairs of its scene
    /// seed, from the start of the validation split on (default: the
    /// split, a fifth of --synth-count); pairs past the training folder's
    /// end are generated for the measurement and never trained on.
    #[arg(long)]
    val_count: Option<usize>,
    /// Train nothing: write the tables from the runs of the plan already
    /// finished in --out (the others are named and left out), e.g. after
    /// several processes shared the plan.
    #[arg(long)]
    no_train: bool,
}

impl Args {
    fn varied(&self) -> Varied {
        match (self.data_seed, self.init_seed) {
            (Some(data), _) => Varied::Init { data },
            (None, Some(init)) => Varied::Data { init },
            (None, None) => Varied::Both,
        }
    }

    /// The run of `row` with `seeds` on `data` (--data with the pairs
    /// options applied).
    fn run_config(&self, data: &DataSource, row: &Row, seeds: &Seeds) -> TrainConfig {
        TrainConfig {
            preset: self.preset,
            data: data.clone(),
            synth_dir: self.synth_dir.clone(),
            synth_count: self.synth_count,
            synth_size: self.synth_size,
            crop: self.crop,
            steps: self.steps,
            seed: seeds.init,
            data_seed: (seeds.data != seeds.init).then_some(seeds.data),
            out: self.out.join(row.folder(seeds)),
            // Only the final validation (over every validation pair) counts.
            validate_every: self.steps,
            keep_checkpoints: 1,
            losses: row.loss_set(),
            weights: WeightConfig {
                ref_smoothness: self.w_ref_smoothness,
                ..WeightConfig::default()
            },
            device: self.device,
            ..TrainConfig::default()
        }
    }

    fn data_name(&self) -> String {
        let weight = if self.w_ref_smoothness == WeightConfig::default().ref_smoothness {
            String::new()
        } else {
            format!(
                "; L_s weighted {} within the refined stage",
                self.w_ref_smoothness
            )
        };
        let data = match &self.data {
            DataSource::Synthetic => format!(
                "generated scenes ({} pairs of {}x{} a scene seed)",
                self.synth_count, self.synth_size.0, self.synth_size.1
            ),
            DataSource::Kitti(p) => format!("KITTI layout at {}", p.display()),
            DataSource::Cityscapes(p) => format!("Cityscapes at {}", p.display()),
            DataSource::Pairs(p) => format!("pairs at {}", p.dir.display()),
        };
        data + &weight
    }

    fn rows(&self) -> Result<Vec<&'static Row>> {
        let mut rows = Vec::new();
        for &n in &self.rows {
            let row = Row::numbered(n)
                .with_context(|| format!("--rows: no row {n} (the table's rows are 1 to 6)"))?;
            if !rows.iter().any(|r: &&Row| r.number == n) {
                rows.push(row);
            }
        }
        rows.sort_by_key(|r| r.number);
        Ok(rows)
    }
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

/// A line above the bar, or on stderr where the bar is not drawn (output
/// to a file: indicatif drops a hidden bar's lines).
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

/// One run of the plan.
struct Planned {
    row: &'static Row,
    seeds: Seeds,
    cfg: TrainConfig,
}

/// Run the plan on `jobs` threads, each with its own pool of `threads`
/// (none: the global pool); the figures in the plan's order.
fn run_plan(
    args: &Args,
    plan: &[Planned],
    validation: &BTreeMap<u64, ValidationSet>,
    threads: Option<usize>,
) -> Result<Vec<RunFigures>> {
    let bar = ProgressBar::new(plan.len() as u64 * args.steps);
    bar.set_style(
        ProgressStyle::with_template("{msg} {bar:25} [{elapsed_precise}<{eta_precise}]")
            .expect("valid template"),
    );
    let next = Mutex::new(0..plan.len());
    let results = Mutex::new(BTreeMap::new());
    let failures = Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    let done = AtomicU64::new(0);
    bar.set_message(format!("0 of {} runs", plan.len()));
    let one = |k: usize| -> Result<Option<RunFigures>> {
        let p = &plan[k];
        let started = Instant::now();
        let counted = AtomicU64::new(0);
        let on_step = |step: u64| {
            bar.inc(step.saturating_sub(counted.swap(step, Ordering::Relaxed)));
        };
        let train = (!args.no_train).then_some(Progress::Steps(&on_step));
        let m = runs::run(&p.cfg, &validation[&p.seeds.data], train).with_context(|| {
            format!(
                "row {} seed {} ({})",
                p.row.number,
                p.seeds.index,
                p.cfg.out.display()
            )
        })?;
        bar.inc(args.steps.saturating_sub(counted.load(Ordering::Relaxed)));
        let Some(m) = m else {
            say(
                &bar,
                format!(
                    "row {} seed {}: not finished, left out of the table",
                    p.row.number, p.seeds.index
                ),
            );
            return Ok(None);
        };
        let f = RunFigures::new(p.row, p.seeds, &m);
        let pct = |v: Option<f64>| v.map_or("—".into(), |v| format!("{:.2} %", 100.0 * v));
        say(
            &bar,
            format!(
                "row {} seed {}: D1-all {} (s.e. {}), D1-noc {}, {:.0} s",
                p.row.number,
                p.seeds.index,
                pct(f.d1_all),
                pct(f.d1_all_se),
                pct(f.d1_noc),
                started.elapsed().as_secs_f64()
            ),
        );
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        bar.set_message(format!("{n} of {} runs", plan.len()));
        Ok(Some(f))
    };
    let worker = || -> Result<()> {
        let pool = threads
            .map(|n| rayon::ThreadPoolBuilder::new().num_threads(n).build())
            .transpose()
            .context("cannot start a run's threads")?;
        while !stop.load(Ordering::Relaxed) {
            let Some(k) = next.lock().expect("plan lock").next() else {
                break;
            };
            let result = match &pool {
                Some(pool) => pool.install(|| one(k)),
                None => one(k),
            };
            match result {
                Ok(Some(f)) => {
                    results.lock().expect("results lock").insert(k, f);
                }
                Ok(None) => {}
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    failures
                        .lock()
                        .expect("failures lock")
                        .push(format!("{e:#}"));
                }
            }
        }
        Ok(())
    };
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..args.jobs).map(|_| s.spawn(worker)).collect();
        for h in handles {
            if let Err(e) = h.join().expect("a run's thread panicked") {
                failures
                    .lock()
                    .expect("failures lock")
                    .push(format!("{e:#}"));
            }
        }
    });
    bar.finish_and_clear();
    let failures = failures.into_inner().expect("failures lock");
    if !failures.is_empty() {
        bail!("{}", failures.join("\n"));
    }
    Ok(results
        .into_inner()
        .expect("results lock")
        .into_values()
        .collect())
}

fn run(args: &Args) -> Result<()> {
    if args.seeds == 0 {
        bail!("--seeds 0: at least one seed");
    }
    if args.jobs == 0 || args.threads == Some(0) {
        bail!("--jobs and --threads: at least 1");
    }
    if args.jobs > 1 && args.device != Device::Cpu {
        bail!(
            "--jobs {} --device {}: the runs of one process would share the GPU's one stream; start several `ablation` processes on disjoint --rows or seeds into one --out instead (scripts/ablation-device.sh does)",
            args.jobs,
            args.device
        );
    }
    if let Some(p) = args.precision {
        p.apply();
    }
    tensor::device::check_available(args.device)
        .map_err(|e| anyhow::anyhow!("--device {}: {e}", args.device))?;
    let rows = args.rows()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}: cannot create", args.out.display()))?;
    let last = args.first_seed.checked_add(args.seeds).with_context(|| {
        format!(
            "--first-seed {} --seeds {}: too large",
            args.first_seed, args.seeds
        )
    })?;
    let seeds: Vec<u64> = (args.first_seed..last).collect();
    let varied = args.varied();
    let data = args.pairs.apply(args.data.clone())?;
    // Seed by seed: an interrupted ablation has whole seeds to compare.
    let plan: Vec<Planned> = seeds
        .iter()
        .flat_map(|&s| {
            let data = &data;
            rows.iter().map(move |&row| {
                let seeds = varied.seeds(s);
                Planned {
                    row,
                    seeds,
                    cfg: args.run_config(data, row, &seeds),
                }
            })
        })
        .collect();
    // Each scene set is generated (once) before runs that share it start.
    let mut validation = BTreeMap::new();
    for p in &plan {
        if let std::collections::btree_map::Entry::Vacant(e) = validation.entry(p.seeds.data) {
            p.cfg.validate()?;
            data_root(&p.cfg, false)?;
            e.insert(validation_set(&p.cfg, args.val_count)?);
        }
    }
    let threads = match (args.threads, args.jobs) {
        (None, 1) => None,
        (Some(n), _) => Some(n),
        (None, jobs) => {
            Some((std::thread::available_parallelism().map_or(1, |n| n.get()) / jobs).max(1))
        }
    };
    let started = Instant::now();
    let figures = run_plan(args, &plan, &validation, threads)?;
    let setup = Setup {
        data: args.data_name(),
        steps: args.steps,
        seeds: seeds.clone(),
        varied,
        validation: match args.data {
            DataSource::Synthetic => {
                let split = dispsegnet::data::Split::Val.range(args.synth_count);
                let count = args.val_count.unwrap_or(split.len());
                format!("each scene seed's {}", generated_pairs(&plan[0].cfg, count))
            }
            _ => validation[&plan[0].seeds.data].source.clone(),
        },
    };
    let md = markdown(&figures, &setup);
    let write = |name: &str, bytes: &[u8]| {
        layers::write_atomic(&args.out.join(name), bytes).with_context(|| format!("writing {name}"))
    };
    write("ablation.md", md.as_bytes())?;
    write(
        "ablation.json",
        serde_json::to_string_pretty(&figures)?.as_bytes(),
    )?;
    write_chart(&figures, &args.out.join("ablation.png"))?;
    println!("{md}");
    println!(
        "{} runs in {:.0} s; tables in {}",
        figures.len(),
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}

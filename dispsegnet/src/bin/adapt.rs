//! `adapt`: from a folder of your own stereo pairs to their maps in one
//! command (docs/real-pairs.md). Three stages, each kept on disk:
//!
//! 1. the synthetic start: the preset trained on generated street scenes
//!    as the default `train` run trains it (`--start-steps`), made once per
//!    preset, seed and length under `--starts` and reused by later calls
//!    (or given with `--start CHECKPOINT`; none with `--scratch`);
//! 2. the adaptation: that network trained on the pairs, unsupervised, on
//!    random crops (`--steps`, `--crop`, `--lr-halve-every`), in OUT/train;
//! 3. every pair's maps, raw in OUT/raw/NAME and post-processed in
//!    OUT/postprocessed/NAME (the files `infer --batch` writes), and where
//!    the folder has ground truth each pair's figures, printed and written
//!    to OUT/scores.json.
//!
//! Called again with the same flags it reuses what is done and continues
//! a stage that was cut; a folder holding a run of other settings is
//! refused, naming it.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dispsegnet::cli::{PairsFlags, RunFlags};
use dispsegnet::data::pairs::PairsSource;
use dispsegnet::data::{Dataset, Split, StereoSample};
use dispsegnet::evaluate::DisparityFigures;
use dispsegnet::maps::{predict_pair, write_maps, MapOptions, Pair, Written};
use dispsegnet::metrics::StereoMetrics;
use dispsegnet::model::Preset;
use dispsegnet::train::{checkpoints, open_split, parse_size, train, DataSource, TrainConfig};
use serde::Serialize;
use tensor::{Device, Tensor};

/// Adapt DispSegNet to a folder of stereo pairs and write their maps.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// The folder of pairs, as `train --data pairs:DIR` takes it.
    #[arg(long, value_name = "pairs:DIR")]
    data: DataSource,
    #[command(flatten)]
    pairs: PairsFlags,
    /// Network size: tiny (CPU minutes) or paper (the paper's network; a
    /// GPU's work).
    #[arg(long, default_value = "tiny")]
    preset: Preset,
    /// Seed of the initial weights, the generated scenes and the crops.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The synthetic start to adapt (a checkpoint of `train` or of an
    /// earlier `adapt`); without it one is made, or reused, under --starts.
    #[arg(long, value_name = "CHECKPOINT")]
    start: Option<PathBuf>,
    /// No synthetic start: the adaptation trains the network from its
    /// initial weights (--seed's). The paper preset learns this way too
    /// (docs/real-pairs.md: on a GPU, raw as good, post-processed about 3
    /// points of bad-2.0 behind a synthetic start on Aloe).
    #[arg(long, conflicts_with = "start")]
    scratch: bool,
    /// Where synthetic starts are kept, one folder per preset,
    /// --refine-image, seed, --maxdisp, --start-scenes and --start-steps,
    /// beside the generated scenes they train on (STARTS/data).
    #[arg(long, default_value = "runs/starts", conflicts_with_all = ["start", "scratch"])]
    starts: PathBuf,
    /// Generated scenes of the synthetic start (the default `train`
    /// run's).
    #[arg(long, default_value_t = TrainConfig::default().synth_count, conflicts_with_all = ["start", "scratch"])]
    start_scenes: usize,
    /// Steps of the synthetic start (the default `train` run's).
    #[arg(long, default_value_t = TrainConfig::default().steps, conflicts_with_all = ["start", "scratch"])]
    start_steps: u64,
    /// Steps of the adaptation on the pairs.
    #[arg(long, default_value_t = 3000)]
    steps: u64,
    /// Crop size HxW of the adaptation's training pairs.
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    crop: (usize, usize),
    /// Halve the adaptation's learning rate every N steps.
    #[arg(long, default_value_t = 1500)]
    lr_halve_every: u64,
    /// Disparity range of the network (default: the preset's).
    #[arg(long)]
    maxdisp: Option<usize>,
    /// Occlusion-aware photometric terms in the adaptation (`train
    /// --occlusion-mask`).
    #[arg(long)]
    occlusion_mask: bool,
    /// A refinement that sees the image (`train --refine-image`), in both
    /// stages: the synthetic start is then one of its own.
    #[arg(long)]
    refine_image: bool,
    /// Output folder: train/, raw/, postprocessed/ and scores.json.
    #[arg(long, default_value = "runs/adapt")]
    out: PathBuf,
    /// Focal length in pixels, for the point clouds.
    #[arg(long, default_value_t = MapOptions::default().focal)]
    focal: f64,
    /// Baseline in metres, for the point clouds.
    #[arg(long, default_value_t = MapOptions::default().baseline)]
    baseline: f64,
    #[command(flatten)]
    run: RunFlags,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

impl Args {
    /// The settings both training stages share.
    fn base(&self) -> TrainConfig {
        TrainConfig {
            preset: self.preset,
            seed: self.seed,
            device: self.run.device,
            maxdisp: self.maxdisp,
            refine_image: self.refine_image,
            ..TrainConfig::default()
        }
    }

    /// The synthetic start this call makes, if it makes one.
    fn start_config(&self) -> TrainConfig {
        let range = self
            .maxdisp
            .map_or(String::new(), |d| format!("-maxdisp{d}"));
        let refine = if self.refine_image {
            "-refineimage"
        } else {
            ""
        };
        let name = format!(
            "{}{refine}-seed{}{range}-{}scenes-{}steps",
            self.preset.name(),
            self.seed,
            self.start_scenes,
            self.start_steps
        );
        TrainConfig {
            steps: self.start_steps,
            synth_count: self.start_scenes,
            synth_dir: self.starts.join("data"),
            out: self.starts.join(name),
            ..self.base()
        }
    }

    /// The adaptation of the network of `start` (None: the initial
    /// weights) on the pairs `data`.
    fn adaptation_config(&self, data: DataSource, start: Option<&Path>) -> TrainConfig {
        TrainConfig {
            data,
            crop: self.crop,
            steps: self.steps,
            lr_halve_every: self.lr_halve_every,
            occlusion_mask: self.occlusion_mask,
            init: start.map(Path::to_path_buf),
            out: self.out.join("train"),
            ..self.base()
        }
    }
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

fn run(args: &Args) -> Result<()> {
    args.run.apply()?;
    if !matches!(args.data, DataSource::Pairs(_)) {
        bail!("--data: adapt takes a folder of pairs, pairs:DIR");
    }
    let data = args.pairs.apply(args.data.clone())?;
    // Everything is checked before the first stage's minutes: the pairs
    // (each readable, sizes agreeing), both stages' settings, --start.
    let pairs = open_split(&reading(&data), Split::All, true)?;
    if pairs.is_empty() {
        bail!("--data: {} holds no pairs", pairs.source());
    }
    let start_cfg = args.start_config();
    start_cfg.validate()?;
    args.adaptation_config(data.clone(), Some(Path::new("start")))
        .validate()?;
    if let Some(start) = &args.start {
        checkpoints::read_saved_run(start).context("--start")?;
    }

    let start = match &args.start {
        Some(p) => Some(p.clone()),
        None if args.scratch => None,
        None => Some(finish(&start_cfg, "synthetic start", args.quiet)?),
    };
    let adaptation = finish(
        &args.adaptation_config(data, start.as_deref()),
        "adaptation",
        args.quiet,
    )?;
    let scores = write_all_maps(args, pairs.as_ref(), &adaptation)?;
    if !scores.is_empty() {
        print_scores(&scores);
        let path = args.out.join("scores.json");
        let json = serde_json::to_string_pretty(&scores).expect("figures serialise");
        layers::write_atomic(&path, json.as_bytes())?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// `data` as the maps read it: at the pairs' own size (`--scale` is
/// applied inside the network, as `infer` does).
fn reading(data: &DataSource) -> TrainConfig {
    let data = match data {
        DataSource::Pairs(p) => DataSource::Pairs(PairsSource {
            scale: 1.0,
            ..p.clone()
        }),
        other => other.clone(),
    };
    TrainConfig {
        data,
        ..TrainConfig::default()
    }
}

/// The final checkpoint of the run `cfg` describes: trained, continued
/// from its newest checkpoint where it was cut, or found done. A folder
/// holding a run of other settings is refused.
fn finish(cfg: &TrainConfig, stage: &str, quiet: bool) -> Result<PathBuf> {
    let resume = match checkpoints::list(&cfg.out).pop() {
        None => None,
        Some((step, path)) => {
            let saved = checkpoints::read_saved_run(&path)?;
            let wanted = cfg.absolute()?;
            if !saved.is_some_and(|s| same_run(&s.config, &wanted)) {
                bail!(
                    "{}: holds a run with other settings than this {stage}'s ({}); choose another --out or --starts, or delete it",
                    cfg.out.display(),
                    path.display()
                );
            }
            if step == cfg.steps {
                println!("{stage}: done before, {}", path.display());
                return Ok(path);
            }
            println!("{stage}: continuing {} from step {step}", path.display());
            Some(path)
        }
    };
    if resume.is_none() {
        println!("{stage}: {} steps into {}", cfg.steps, cfg.out.display());
    }
    let summary = train(cfg, resume.as_deref(), quiet)?;
    println!(
        "{stage}: {} steps in {:.0} s, {}",
        summary.steps,
        summary.seconds,
        summary.checkpoint.display()
    );
    Ok(summary.checkpoint)
}

/// Whether a recorded run is the one wanted, where it ran aside (the
/// device and the loader's threads change no weight).
fn same_run(saved: &TrainConfig, wanted: &TrainConfig) -> bool {
    let aside = |c: &TrainConfig| TrainConfig {
        device: Device::Cpu,
        workers: 0,
        resources_every: 0,
        ..c.clone()
    };
    aside(saved) == aside(wanted)
}

/// One pair's figures, raw and post-processed.
#[derive(Serialize)]
struct Scored {
    pair: String,
    raw: DisparityFigures,
    postprocessed: DisparityFigures,
}

/// Writes every pair's maps, raw and post-processed, with the network of
/// `checkpoint`; returns the figures of the pairs with ground truth.
fn write_all_maps(args: &Args, pairs: &dyn Dataset, checkpoint: &Path) -> Result<Vec<Scored>> {
    let model = args.run.load_model(checkpoint, None)?;
    let mut scores = Vec::new();
    for i in 0..pairs.len() {
        let s = pairs.get(i)?;
        let pair = Pair::of_sample(&s);
        let pred = predict_pair(&model, &pair, args.pairs.scale);
        let write = |postprocess: bool, folder: &str| -> Result<Written> {
            let opts = MapOptions {
                postprocess,
                focal: args.focal,
                baseline: args.baseline,
            };
            write_maps(
                &model,
                &pair,
                &pred,
                &opts,
                &args.out.join(folder).join(&s.name),
            )
        };
        let raw = write(false, "raw")?;
        let post = write(true, "postprocessed")?;
        println!(
            "{}: maps in {} and {}",
            s.name,
            args.out.join("raw").join(&s.name).display(),
            args.out.join("postprocessed").join(&s.name).display()
        );
        if s.disp_occ.is_some() {
            scores.push(Scored {
                pair: s.name.clone(),
                raw: figures(&raw.disparity, &s),
                postprocessed: figures(&post.disparity, &s),
            });
        }
    }
    Ok(scores)
}

/// The figures of a map at the pair's size against its ground truth.
fn figures(disparity: &[f32], s: &StereoSample) -> DisparityFigures {
    let tensor = |v: &[f32]| Tensor::from_vec(v.to_vec(), &[1, 1, s.height, s.width]);
    let mut m = StereoMetrics::default();
    let gt = s
        .disp_occ
        .as_deref()
        .expect("scored pairs have ground truth");
    m.add(
        &tensor(disparity),
        &tensor(gt),
        s.disp_noc.as_deref().map(tensor).as_ref(),
    );
    DisparityFigures::from_metrics(&m)
}

fn print_scores(scores: &[Scored]) {
    let pct = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{:.2}%", 100.0 * v));
    let num = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.3}"));
    println!(
        "{:<24} {:>9} {:>8} {:>7}   {:>9} {:>8} {:>7}",
        "pair", "bad-2.0", "D1", "EPE", "post b2.0", "post D1", "EPE"
    );
    for s in scores {
        println!(
            "{:<24} {:>9} {:>8} {:>7}   {:>9} {:>8} {:>7}",
            s.pair,
            pct(s.raw.bad2),
            pct(s.raw.d1_all),
            num(s.raw.epe),
            pct(s.postprocessed.bad2),
            pct(s.postprocessed.d1_all),
            num(s.postprocessed.epe)
        );
    }
}

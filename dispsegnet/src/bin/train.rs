//! `train`: trains DispSegNet. With no flags: the tiny preset on generated
//! street scenes, on the CPU, in about 15 minutes on 2 cores.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser};
use dispsegnet::cli::PairsFlags;
use dispsegnet::loss::LossSet;
use dispsegnet::model::Preset;
use dispsegnet::train::resume_config::{resumed_config, saved_settings};
use dispsegnet::train::{parse_size, train, DataSource, ParallelConfig, TrainConfig, WeightConfig};
use tensor::Device;

/// Train DispSegNet (disparity without ground truth, guided by semantics).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Network size: tiny or paper.
    #[arg(long, default_value = "tiny")]
    preset: Preset,
    /// Training data: synthetic, kitti:PATH, cityscapes:PATH, or
    /// pairs:PATH (a folder of one's own PNG or JPEG pairs: docs/real-pairs.md).
    #[arg(long, default_value = "synthetic")]
    data: DataSource,
    #[command(flatten)]
    pairs: PairsFlags,
    /// With --data pairs:DIR: train on each pair at each of these
    /// fractions of its size (--scale's), e.g. 1,0.5: crops of several
    /// scales (beyond the SPEC; validation stays at --scale).
    #[arg(long, value_delimiter = ',', value_name = "SCALES")]
    crop_scales: Vec<f64>,
    /// Occlusion-aware photometric loss (beyond the SPEC): the photometric
    /// terms of --losses (init.p, ref.p) leave out the pixels whose match
    /// falls outside the other view or fails a left-right check at 2 px,
    /// as Monodepth2's masks do; trained as the terms
    /// <stage>.occluded_photometric.<view> at the photometric weights
    /// (recorded in the checkpoints: a resume keeps it).
    #[arg(long)]
    occlusion_mask: bool,
    /// The largest disparity instead of the preset's (tiny 64, paper
    /// 192), a multiple of 64: for scenes nearer than that (beyond the
    /// SPEC; the cost volume grows with it).
    #[arg(long)]
    maxdisp: Option<usize>,
    /// The refinement sees the view's image too (beyond the SPEC, for
    /// sharper depth edges): its input is concat(D_init / maxdisp,
    /// embedding, image), 3 more input channels in refine.inp (recorded in
    /// the checkpoints: a resume keeps it; --init needs a checkpoint of
    /// the same network).
    #[arg(long)]
    refine_image: bool,
    /// Random crop of each training pair, HxW.
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    crop: (usize, usize),
    #[arg(long, default_value_t = TrainConfig::default().steps)]
    steps: u64,
    /// Adam learning rate.
    #[arg(long, default_value_t = TrainConfig::default().lr)]
    lr: f64,
    /// Halve the learning rate every N steps (0: never).
    #[arg(long, default_value_t = TrainConfig::default().lr_halve_every)]
    lr_halve_every: u64,
    /// Seed of the generated scenes and of the initialisation (initial
    /// weights, order and crops of the training samples); --data-seed and
    /// --init-seed set one of them apart.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Seed of the generated scene set (default: --seed).
    #[arg(long)]
    data_seed: Option<u64>,
    /// Seed of the initialisation (default: --seed).
    #[arg(long)]
    init_seed: Option<u64>,
    /// cpu, or cuda / cuda:N (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    device: Device,
    /// Data parallelism over these CUDA devices, e.g. 0,1 (needs CUDA and NCCL).
    #[arg(long, value_delimiter = ',')]
    devices: Vec<usize>,
    /// Data parallelism on CPU threads: this many replicas of the model, one
    /// training pair each per step.
    #[arg(long, default_value_t = ParallelConfig::default().replicas)]
    replicas: usize,
    /// With --replicas: batch-norm statistics over all replicas' pairs.
    #[arg(long)]
    sync_bn: bool,
    /// Output folder: checkpoints, log.jsonl, curves.png, samples/, summary.json.
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
    /// Continue the run of this checkpoint, in its folder and with its
    /// settings; a flag given as well replaces the checkpoint's value (a
    /// change of what shapes learning is warned of).
    #[arg(long, value_name = "CHECKPOINT")]
    resume: Option<PathBuf>,
    /// Start from the weights and batch-norm statistics of a `train`
    /// checkpoint or a PyTorch state_dict (safetensors), with a fresh
    /// optimiser at step 0: a fine-tune (--resume continues a run instead).
    #[arg(long, value_name = "CHECKPOINT", conflicts_with = "resume")]
    init: Option<PathBuf>,
    #[arg(long, default_value_t = TrainConfig::default().checkpoint_every)]
    checkpoint_every: u64,
    /// How many checkpoints to keep.
    #[arg(long, default_value_t = TrainConfig::default().keep_checkpoints)]
    keep_checkpoints: usize,
    #[arg(long, default_value_t = TrainConfig::default().validate_every)]
    validate_every: u64,
    /// Validation pairs used during training (the final validation uses all).
    #[arg(long, default_value_t = TrainConfig::default().val_pairs)]
    val_pairs: usize,
    /// Synthetic data: number of pairs, size HxW, and the folder they are kept in.
    #[arg(long, default_value_t = TrainConfig::default().synth_count)]
    synth_count: usize,
    #[arg(long, default_value = "128x256", value_parser = parse_size)]
    synth_size: (usize, usize),
    #[arg(long, default_value = "runs/data")]
    synth_dir: PathBuf,
    /// Stage weights of SPEC §4 (Loss = w_init·L_init + w_ref·L_ref + w_seg·L_seg).
    #[arg(long, default_value_t = WeightConfig::default().init)]
    w_init: f64,
    #[arg(long, default_value_t = WeightConfig::default().refined)]
    w_ref: f64,
    #[arg(long, default_value_t = WeightConfig::default().segmentation)]
    w_seg: f64,
    /// Loss weights within the initial stage.
    #[arg(long, default_value_t = WeightConfig::default().init_photometric)]
    w_init_photometric: f64,
    #[arg(long, default_value_t = WeightConfig::default().init_consistency)]
    w_init_consistency: f64,
    #[arg(long, default_value_t = WeightConfig::default().init_regularisation)]
    w_init_regularisation: f64,
    /// Loss weights within the refined stage.
    #[arg(long, default_value_t = WeightConfig::default().ref_photometric)]
    w_ref_photometric: f64,
    #[arg(long, default_value_t = WeightConfig::default().ref_consistency)]
    w_ref_consistency: f64,
    #[arg(long, default_value_t = WeightConfig::default().ref_smoothness)]
    w_ref_smoothness: f64,
    /// The loss terms to train on, as the paper's ablation table names
    /// them: any of init.p, init.c, init.r (photometric, consistency,
    /// regularisation on D_init), ref.p, ref.c, ref.s (photometric,
    /// consistency, smoothness on the refined D) and seg. Without a ref.*
    /// term there is no refinement stage (D = D_init).
    #[arg(long, default_value_t = LossSet::all())]
    losses: LossSet,
    /// Shorthand: --losses without ref.s.
    #[arg(long)]
    no_smoothness: bool,
    /// Shorthand: --losses without seg.
    #[arg(long)]
    no_segmentation: bool,
    /// Shorthand: --losses without ref.p, ref.c, ref.s (no refinement
    /// stage: D = D_init, L_seg warps with D_init).
    #[arg(long)]
    no_refine: bool,
    /// Skip a batch whose loss or gradient is not finite (default: stop).
    #[arg(long)]
    skip_nonfinite: bool,
    /// Background data-loading threads.
    #[arg(long, default_value_t = TrainConfig::default().workers)]
    workers: usize,
    /// Every N steps, log resident memory and open file descriptors to
    /// log.jsonl (0: never).
    #[arg(long, value_name = "N", default_value_t = 0)]
    log_resources: u64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// GPU arithmetic of f32 convolutions: fp32 (strict IEEE, the
    /// default) or tf32 (tensor cores); overrides DISPSEGNET_TF32.
    #[arg(long, value_enum)]
    precision: Option<dispsegnet::settings::Precision>,
}

impl Args {
    /// The configuration the flags make, their pairs options applied to
    /// `data` (--data's, or a resumed run's).
    fn config(&self, data: DataSource) -> Result<TrainConfig, dispsegnet::Error> {
        Ok(TrainConfig {
            preset: self.preset,
            data: self.data(data)?,
            synth_count: self.synth_count,
            synth_size: self.synth_size,
            synth_dir: self.synth_dir.clone(),
            crop: self.crop,
            steps: self.steps,
            lr: self.lr,
            lr_halve_every: self.lr_halve_every,
            seed: self.init_seed.unwrap_or(self.seed),
            // Recorded only where it differs: the default run's
            // configuration is as before the seeds were split.
            data_seed: Some(self.data_seed.unwrap_or(self.seed))
                .filter(|&d| d != self.init_seed.unwrap_or(self.seed)),
            out: self.out.clone(),
            checkpoint_every: self.checkpoint_every,
            keep_checkpoints: self.keep_checkpoints,
            validate_every: self.validate_every,
            val_pairs: self.val_pairs,
            weights: WeightConfig {
                init: self.w_init,
                refined: self.w_ref,
                segmentation: self.w_seg,
                init_photometric: self.w_init_photometric,
                init_consistency: self.w_init_consistency,
                init_regularisation: self.w_init_regularisation,
                ref_photometric: self.w_ref_photometric,
                ref_consistency: self.w_ref_consistency,
                ref_smoothness: self.w_ref_smoothness,
            },
            losses: self.losses.clone().without(
                self.no_smoothness,
                self.no_segmentation,
                self.no_refine,
            ),
            occlusion_mask: self.occlusion_mask,
            init: self.init.clone(),
            skip_nonfinite: self.skip_nonfinite,
            workers: self.workers,
            resources_every: self.log_resources,
            parallel: ParallelConfig {
                replicas: self.replicas,
                sync_bn: self.sync_bn,
            },
            device: self.device,
            maxdisp: self.maxdisp,
            refine_image: self.refine_image,
        })
    }

    fn data(&self, data: DataSource) -> Result<DataSource, dispsegnet::Error> {
        match self.pairs.apply(data)? {
            DataSource::Pairs(mut p) => {
                p.crop_scales = self.crop_scales.clone();
                Ok(DataSource::Pairs(p))
            }
            _ if !self.crop_scales.is_empty() => Err(dispsegnet::Error::Setting {
                setting: "--crop-scales".into(),
                problem: "only with --data pairs:DIR".into(),
            }),
            other => Ok(other),
        }
    }
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    let matches = Args::command().get_matches();
    let args = Args::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let given = |id: &str| matches.value_source(id) == Some(ValueSource::CommandLine);
    dispsegnet::cli::exit_code(run(&args, &given))
}

/// `given(id)`: whether the flag of clap id `id` is on the command line.
fn run(args: &Args, given: &dyn Fn(&str) -> bool) -> anyhow::Result<()> {
    if let Some(p) = args.precision {
        p.apply();
    }
    tensor::device::check_available(args.device)
        .map_err(|e| anyhow::anyhow!("--device {}: {e}", args.device))?;
    if !args.devices.is_empty() {
        let list: Vec<String> = args.devices.iter().map(|d| d.to_string()).collect();
        let why = if cfg!(feature = "cuda") {
            "multi-GPU data parallelism needs a NCCL communicator, which this build does not have (--replicas N runs replicas on CPU threads)".to_string()
        } else {
            tensor::device::cuda_unavailable().to_string()
        };
        anyhow::bail!("--devices {}: {why}", list.join(","));
    }
    // A resume continues the checkpoint's run with its settings, but for
    // the flags given.
    let cfg = match &args.resume {
        Some(ckpt) => {
            let saved = saved_settings(ckpt)?;
            let data = match &saved {
                Some(s) if !given("data") => s.data.clone(),
                _ => args.data.clone(),
            };
            resumed_config(ckpt, saved.as_ref(), &args.config(data)?, given)?
        }
        None => args.config(args.data.clone())?,
    };
    let s = train(&cfg, args.resume.as_deref(), args.quiet)?;
    let pct = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{:.2}%", 100.0 * v));
    let speed = s.steps_per_second.map_or_else(
        || "no step left to train".to_string(),
        |v| format!("{v:.2} steps/s"),
    );
    let what = match s.resumed_from {
        0 => format!("trained {} steps", s.steps),
        from if from == s.steps => format!("resumed at its last step, {from}"),
        from if from + 1 == s.steps => format!("trained step {} (resumed at step {from})", s.steps),
        from => format!(
            "trained steps {}-{} (resumed at step {from})",
            from + 1,
            s.steps
        ),
    };
    println!(
        "{what} in {:.0} s ({speed}): D1-all {}, D1-noc {}, EPE {}, mIoU {} on {} validation pairs",
        s.seconds,
        pct(s.d1_all),
        pct(s.d1_noc),
        s.epe.map_or("n/a".into(), |e| format!("{e:.3} px")),
        pct(s.miou),
        s.validation_pairs
    );
    println!(
        "outputs in {} (checkpoint {})",
        cfg.out.display(),
        s.checkpoint.display()
    );
    Ok(())
}

//! The training loop: data in the background, forward, the losses of
//! SPEC §4, backward, Adam; progress, log, checkpoints, validation, plot,
//! sample predictions and the summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use layers::optim::Adam;
use layers::Module;
use serde::Serialize;

use crate::data::{open_dataset, Dataset, Loader, LoaderConfig, PairsDataset, Split, StereoSample};
use crate::evaluate::{evaluate, EvalReport, Prediction};
use crate::loss::{term_kind, Loss, LossWeights, TableTerm};
use crate::model::DispSegNet;
use crate::output::{write_disparity_color_png, write_error_map_png, write_segmentation_png};
use crate::plot::save_png;

use super::checkpoints;
use super::config::{DataSource, TrainConfig};
use super::data_folder::data_root;
use super::log::{Log, Record, StepRecord, ValidationRecord};
use super::replicas::{default_threads, optimizer, Replicas};
use super::resources::ResourceRecord;
use super::step::StepOutcome;

/// What `summary.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub steps: u64,
    /// The step this process started from: 0, or the step of the
    /// checkpoint it resumed.
    pub resumed_from: u64,
    pub seconds: f64,
    /// Training speed of this process: its steps over the time they took
    /// (data loading included; validation and checkpoints not); `None`
    /// where it trained no step (resumed from the run's final checkpoint).
    pub steps_per_second: Option<f64>,
    pub d1_all: Option<f64>,
    pub d1_noc: Option<f64>,
    pub epe: Option<f64>,
    pub miou: Option<f64>,
    pub validation_pairs: usize,
    pub checkpoint: PathBuf,
}

/// One split of a run's data: a folder of pairs as its options say, any
/// other folder as [`open_dataset`] guesses its layout.
pub fn open_split(cfg: &TrainConfig, split: Split, quiet: bool) -> Result<Box<dyn Dataset>> {
    Ok(match &cfg.data {
        DataSource::Pairs(p) => Box::new(PairsDataset::open(p, split)?),
        _ => open_dataset(&data_root(cfg, quiet)?, split)?,
    })
}

/// The data sets of a run: training pairs and validation pairs.
pub fn open_data(cfg: &TrainConfig, quiet: bool) -> Result<(Arc<dyn Dataset>, Arc<dyn Dataset>)> {
    let train: Arc<dyn Dataset> = open_split(cfg, Split::Train, quiet)?.into();
    let val: Arc<dyn Dataset> = open_split(cfg, Split::Val, quiet)?.into();
    if train.is_empty() {
        bail!("{}: no training pairs", data_root(cfg, quiet)?.display());
    }
    Ok((train, val))
}

fn write_samples(
    dir: &Path,
    step: u64,
    s: &StereoSample,
    p: &Prediction,
    maxdisp: f32,
) -> Result<(), crate::Error> {
    let (w, h) = (s.width, s.height);
    let stem = dir.join(format!("step-{step:07}-{}", s.name));
    let disp: Vec<f32> = p.disp.to_vec_f64().into_iter().map(|v| v as f32).collect();
    write_disparity_color_png(&stem.with_extension("disp.png"), &disp, w, h, Some(maxdisp))?;
    write_segmentation_png(&stem.with_extension("seg.png"), &p.classes(), w, h)?;
    if let Some(gt) = &s.disp_occ {
        write_error_map_png(
            &stem.with_extension("error.png"),
            &disp,
            gt,
            s.disp_noc.as_deref(),
            w,
            h,
        )?;
    }
    Ok(())
}

fn plot(out: &Path, log: &Log) -> Result<()> {
    Ok(save_png(&log.curves.panels(), &out.join("curves.png"))?)
}

fn validation_record(step: u64, r: &EvalReport) -> ValidationRecord {
    ValidationRecord {
        validation_step: step,
        pairs: r.pairs,
        d1_all: r.raw.d1_all,
        d1_noc: r.raw.d1_noc,
        epe: r.raw.epe,
        miou: r.miou,
    }
}

fn pct(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |v| format!("{:.2}%", 100.0 * v))
}

fn describe(r: &ValidationRecord) -> String {
    format!(
        "D1-all {}, D1-noc {}, EPE {}, mIoU {} ({} pairs)",
        pct(r.d1_all),
        pct(r.d1_noc),
        r.epe.map_or("n/a".into(), |e| format!("{e:.3} px")),
        pct(r.miou),
        r.pairs
    )
}

/// What a resumed run says when its extra loss terms (`here`) are not
/// those the checkpoint records (`saved`).
fn extra_terms_change(here: &LossWeights, saved: &LossWeights) -> Option<String> {
    (here != saved).then(|| {
        format!(
            "extra loss terms: {} here, {} in the checkpoint",
            describe_terms(here),
            describe_terms(saved)
        )
    })
}

/// `name=weight, …`, or `none`.
fn describe_terms(w: &LossWeights) -> String {
    let parts: Vec<String> = w.iter().map(|(n, w)| format!("{n}={w}")).collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

/// The progress bar's message: the loss and its terms summed by kind
/// ([`term_kind`]), as the curves sum them.
fn progress_message(loss: f64, values: &BTreeMap<String, f64>) -> String {
    let mut by_kind: BTreeMap<&str, f64> = BTreeMap::new();
    for (name, v) in values {
        *by_kind.entry(term_kind(name)).or_default() += v;
    }
    let kinds: Vec<String> = by_kind.iter().map(|(k, v)| format!("{k} {v:.4}")).collect();
    format!("loss {loss:.4} ({})", kinds.join(", "))
}

/// The network a run starts from: its initial weights are the
/// initialisation seed's (`cfg.seed`), whatever the scenes' seed.
pub fn initial_model(cfg: &TrainConfig) -> Result<DispSegNet, crate::Error> {
    DispSegNet::new(cfg.model_config(), cfg.seed)
}

/// How a run shows its progress.
pub enum Progress<'a> {
    /// A progress bar (and the validations) on the terminal.
    Bar,
    /// Nothing.
    Quiet,
    /// Nothing printed; the step just finished is handed to the function
    /// (a caller that draws its own bar over several runs).
    Steps(&'a dyn Fn(u64)),
}

/// Train as `cfg` says; `resume` continues from a checkpoint of this run.
pub fn train(cfg: &TrainConfig, resume: Option<&Path>, quiet: bool) -> Result<Summary> {
    let progress = if quiet {
        Progress::Quiet
    } else {
        Progress::Bar
    };
    train_with(cfg, resume, progress, &Loss::default())
}

/// As [`train`], showing progress as `progress` says, and training on the
/// terms of `extra` (at their weights) beside the built-in terms `cfg`
/// gives: each is computed on every step, added to the total loss with its
/// weight, written to `log.jsonl` under its name, shown on the progress
/// bar and in `curves.png`, and recorded (name and weight) in the
/// checkpoints; resuming with other extra terms than the checkpoint's
/// warns, as other changed settings do. A name clash with a built-in term
/// is an error.
pub fn train_with(
    cfg: &TrainConfig,
    resume: Option<&Path>,
    progress: Progress,
    extra: &Loss,
) -> Result<Summary> {
    let quiet = !matches!(progress, Progress::Bar);
    cfg.validate()?;
    let cfg = &cfg.absolute()?;
    let loss = cfg.loss()?.extended(extra)?;
    extra.check_scalars(cfg.crop)?;
    let extra_weights = extra.weights();
    let run_id = checkpoints::claim(&cfg.out, resume)?;
    let start_time = Instant::now();
    let samples_dir = create_folders(&cfg.out)?;
    let (train_set, val_set) = open_data(cfg, quiet)?;
    check_something_to_train(cfg, extra, train_set.as_ref())?;

    let model = prepared_model(cfg, resume)?;
    let mut adam = optimizer(cfg, &model);
    let start = match resume {
        Some(p) => resumed_step(p, cfg, &model, &mut adam, &extra_weights)?,
        None => 0,
    };
    let replicas = Replicas::start(
        cfg,
        &loss,
        &model,
        &mut adam,
        default_threads(cfg.parallel.replicas),
    )?;
    let mut log = Log::open(&cfg.out, resume.map(|_| start))?;
    let mut loader = data_loader(cfg, &train_set, start, replicas.count())?;
    let bar = progress_bar(quiet, cfg.steps, start);
    let validation = Validation {
        model: &model,
        set: val_set.as_ref(),
        samples_dir: &samples_dir,
        maxdisp: cfg.model_config().maxdisp as f32,
        out: &cfg.out,
        bar: &bar,
    };
    if start == 0 && !val_set.is_empty() {
        validation.run(0, cfg.val_pairs, false, &mut log)?;
    }

    model.train();
    let mut last_ckpt = resume.map(Path::to_path_buf);
    let mut step_seconds = 0.0;
    for step in start + 1..=cfg.steps {
        let batch = Batch {
            cfg,
            model: &model,
            replicas: &replicas,
            bar: &bar,
        };
        step_seconds += batch.train(step, &mut loader, &mut adam, &mut log)?;
        if let Progress::Steps(f) = &progress {
            f(step);
        }
        if cfg.resources_every > 0 && step % cfg.resources_every == 0 {
            log.push(Record::Resources(ResourceRecord::now(step)))?;
        }
        // Validation before the checkpoint: a run killed between the two
        // resumes from the previous checkpoint and validates again, so the
        // log never lacks a validation.
        if step % cfg.validate_every == 0 && step != cfg.steps && !val_set.is_empty() {
            validation.run(step, cfg.val_pairs, false, &mut log)?;
        }
        if step % cfg.checkpoint_every == 0 || step == cfg.steps {
            last_ckpt = Some(checkpoints::save(
                &cfg.out,
                &run_id,
                &model,
                &adam,
                cfg,
                &extra_weights,
                step,
            )?);
        }
    }
    bar.finish_and_clear();
    drop(loader);
    drop(replicas);

    let report = if val_set.is_empty() {
        EvalReport::default()
    } else {
        validation.run(cfg.steps, usize::MAX, true, &mut log)?
    };
    let summary = Summary {
        steps: cfg.steps,
        resumed_from: start,
        seconds: start_time.elapsed().as_secs_f64(),
        steps_per_second: (cfg.steps > start)
            .then(|| (cfg.steps - start) as f64 / step_seconds.max(f64::MIN_POSITIVE)),
        d1_all: report.raw.d1_all,
        d1_noc: report.raw.d1_noc,
        epe: report.raw.epe,
        miou: report.miou,
        validation_pairs: report.pairs,
        checkpoint: last_ckpt.expect("the last step writes a checkpoint"),
    };
    write_summary(&cfg.out, &summary, &report)?;
    Ok(summary)
}

/// The run's output folder and its `samples/` (returned).
fn create_folders(out: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create output folder", out.display()))?;
    let samples_dir = out.join("samples");
    std::fs::create_dir_all(&samples_dir)
        .with_context(|| format!("{}: cannot create", samples_dir.display()))?;
    Ok(samples_dir)
}

/// Refuse a run whose only terms are L_seg on data without labels.
fn check_something_to_train(
    cfg: &TrainConfig,
    extra: &Loss,
    train_set: &dyn Dataset,
) -> Result<()> {
    if cfg.losses.iter().all(|t| t == TableTerm::Segmentation)
        && extra.is_empty()
        && !train_set.has_labels()
    {
        bail!(
            "losses {} (train --losses): the training data has no semantic labels, so L_seg is 0 and there is nothing to train on",
            cfg.losses
        );
    }
    Ok(())
}

/// The initial network on the run's device, with the weights of `--init`
/// unless the run resumes (the checkpoint's then replace them).
fn prepared_model(cfg: &TrainConfig, resume: Option<&Path>) -> Result<DispSegNet> {
    let model = initial_model(cfg)?;
    tensor::device::check_available(cfg.device)
        .map_err(|e| anyhow::anyhow!("device {} (train --device): {e}", cfg.device))?;
    model.to_device(cfg.device);
    if let (Some(init), None) = (&cfg.init, resume) {
        crate::weights::init_from(init, &model, cfg.preset)?;
    }
    Ok(model)
}

/// Load the checkpoint `path` into `model` and `adam`, warn of settings
/// other than its run's, and return its step (refused past `cfg.steps`;
/// at `cfg.steps` only the final validation and summary are left: a run
/// killed after its last checkpoint).
fn resumed_step(
    path: &Path,
    cfg: &TrainConfig,
    model: &DispSegNet,
    adam: &mut Adam,
    extra_weights: &LossWeights,
) -> Result<u64> {
    let mut r = checkpoints::resume(path, model, adam, cfg)?;
    match &r.unreadable {
        Some(why) => eprintln!(
            "warning: {}: the checkpoint's settings cannot be read ({why}); not compared with this run's",
            path.display()
        ),
        None => r
            .changed
            .extend(extra_terms_change(extra_weights, &r.extra_terms)),
    }
    if !r.changed.is_empty() {
        eprintln!(
            "warning: {}: resuming with other settings than the checkpoint's run: {}",
            path.display(),
            r.changed.join("; ")
        );
    }
    if r.step > cfg.steps {
        bail!(
            "{}: checkpoint is already at step {}, past --steps {}",
            path.display(),
            r.step,
            cfg.steps
        );
    }
    Ok(r.step)
}

/// The training samples from step `start + 1` on: sample k of the run is
/// the same whether or not the run was resumed (with as many replicas:
/// each step takes one sample per replica).
fn data_loader(
    cfg: &TrainConfig,
    train_set: &Arc<dyn Dataset>,
    start: u64,
    replicas: usize,
) -> Result<Loader> {
    Ok(Loader::new(
        Arc::clone(train_set),
        LoaderConfig {
            crop: Some(cfg.crop),
            seed: cfg.seed,
            shuffle: true,
            workers: cfg.workers,
            start: start as usize * replicas,
            ..Default::default()
        },
    )?)
}

/// The terminal's progress bar (hidden when quiet), at step `start`.
fn progress_bar(quiet: bool, steps: u64, start: u64) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(steps)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:25} {pos}/{len} {msg} [{elapsed_precise}<{eta_precise}, {per_sec}]",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(start);
    bar
}

/// A validation of the run's network: its report, logged, printed above
/// the bar and plotted, and the first pair's prediction in `samples/`.
struct Validation<'a> {
    model: &'a DispSegNet,
    set: &'a dyn Dataset,
    samples_dir: &'a Path,
    maxdisp: f32,
    out: &'a Path,
    bar: &'a ProgressBar,
}

impl Validation<'_> {
    /// Validate at `step` on the first `pairs` pairs (post-processed if
    /// `post`); the network is back in training mode after.
    fn run(&self, step: u64, pairs: usize, post: bool, log: &mut Log) -> Result<EvalReport> {
        let n = self.set.len().min(pairs);
        let mut first = true;
        let report = evaluate(self.model, self.set, 0..n, post, |s, p| {
            if first {
                first = false;
                write_samples(self.samples_dir, step, s, p, self.maxdisp)?;
            }
            Ok(())
        })?;
        self.model.train();
        let rec = validation_record(step, &report);
        self.bar
            .println(format!("step {step}: validation {}", describe(&rec)));
        log.push(Record::Validation(rec))?;
        plot(self.out, log)?;
        Ok(report)
    }
}

/// One training step's work on the replicas.
struct Batch<'a> {
    cfg: &'a TrainConfig,
    model: &'a DispSegNet,
    replicas: &'a Replicas,
    bar: &'a ProgressBar,
}

impl Batch<'_> {
    /// Step `step`: a sample per replica, forward and backward, the
    /// optimiser step (or the batch skipped, or an error, where the loss
    /// or a gradient is not finite), its record in the log and on the bar;
    /// returns its seconds.
    fn train(&self, step: u64, loader: &mut Loader, adam: &mut Adam, log: &mut Log) -> Result<f64> {
        let t0 = Instant::now();
        let samples = (0..self.replicas.count())
            .map(|_| Ok(loader.next().context("the data loader stopped")??))
            .collect::<Result<Vec<_>>>()?;
        let StepOutcome {
            loss,
            terms: values,
            problem,
        } = self
            .replicas
            .step(self.model, samples)
            .with_context(|| format!("step {step}"))?;
        let skipped = problem.is_some();
        if let Some(what) = problem {
            if !self.cfg.skip_nonfinite {
                bail!("step {step}: {what}; stopped before the optimiser step (no checkpoint written with it). Pass --skip-nonfinite to skip such batches.");
            }
            self.bar.println(format!(
                "step {step}: {what}; batch skipped (--skip-nonfinite)"
            ));
        } else {
            adam.step();
        }
        adam.zero_grad();
        let seconds = t0.elapsed().as_secs_f64();
        log.push(Record::Step(StepRecord {
            step,
            loss,
            terms: values.clone(),
            lr: adam.lr(),
            seconds,
            skipped,
        }))?;
        self.bar.set_message(progress_message(loss, &values));
        self.bar.set_position(step);
        Ok(seconds)
    }
}

/// `summary.json` and `validation.json`, each written atomically.
fn write_summary(out: &Path, summary: &Summary, report: &EvalReport) -> Result<()> {
    layers::write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(summary)?.as_bytes(),
    )?;
    layers::write_atomic(
        &out.join("validation.json"),
        serde_json::to_string_pretty(report)?.as_bytes(),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bar_sums_terms_by_the_kind_the_curves_use() {
        // The masked photometric terms are a kind of their own, as in the
        // curves (a substring match counted them as photometric here).
        let values: BTreeMap<String, f64> = [
            ("init.photometric.left", 1.0),
            ("ref.photometric.right", 2.0),
            ("ref.occluded_photometric.left", 4.0),
            ("segmentation.left", 8.0),
            ("census", 16.0),
        ]
        .into_iter()
        .map(|(n, v)| (n.to_string(), v))
        .collect();
        assert_eq!(
            progress_message(31.0, &values),
            "loss 31.0000 (census 16.0000, occluded_photometric 4.0000, \
             photometric 3.0000, segmentation 8.0000)"
        );
    }

    #[test]
    fn other_extra_terms_than_the_checkpoints_are_named() {
        let mut census = LossWeights::empty();
        census.set("census", 0.01);
        let none = LossWeights::empty();
        assert_eq!(extra_terms_change(&census, &census), None);
        assert_eq!(
            extra_terms_change(&none, &census).unwrap(),
            "extra loss terms: none here, census=0.01 in the checkpoint"
        );
        let mut heavier = census.clone();
        heavier.set("census", 0.1);
        assert!(extra_terms_change(&heavier, &census)
            .unwrap()
            .contains("census=0.1 here"));
    }
}

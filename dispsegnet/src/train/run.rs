//! The training loop: data in the background, forward, the losses of
//! SPEC §4, backward, Adam; progress, log, checkpoints, validation, plot,
//! sample predictions and the summary.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use layers::Module;
use serde::Serialize;

use crate::data::{open_dataset, Dataset, Loader, LoaderConfig, PairsDataset, Split, StereoSample};
use crate::evaluate::{evaluate, EvalReport, Prediction};
use crate::loss::{Loss, LossWeights, TableTerm};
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

/// The progress bar's message: the loss, the built-in terms summed by
/// kind, and each extra term by name.
fn progress_message(
    loss: f64,
    values: &std::collections::BTreeMap<String, f64>,
    extra: &Loss,
) -> String {
    let is_extra = |n: &str| extra.names().any(|e| e == n);
    let kind = |kind: &str| {
        values
            .iter()
            .filter(|(n, _)| !is_extra(n) && n.contains(kind))
            .map(|(_, v)| v)
            .sum::<f64>()
    };
    let mut msg = format!(
        "loss {loss:.4} (photo {:.3} cons {:.3} reg {:.4} smooth {:.4} seg {:.3}",
        kind("photometric"),
        kind("consistency"),
        kind("regularisation"),
        kind("smoothness"),
        kind("segmentation")
    );
    for name in extra.names() {
        if let Some(v) = values.get(name) {
            msg.push_str(&format!(" {name} {v:.4}"));
        }
    }
    msg.push(')');
    msg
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
    let loss = Loss::builtin(&cfg.loss_weights())?.extended(extra)?;
    extra.check_scalars(cfg.crop)?;
    let extra_weights = extra.weights();
    if resume.is_none() {
        checkpoints::refuse_existing_run(&cfg.out)?;
    }
    let start_time = Instant::now();
    std::fs::create_dir_all(&cfg.out)
        .with_context(|| format!("{}: cannot create output folder", cfg.out.display()))?;
    let samples_dir = cfg.out.join("samples");
    std::fs::create_dir_all(&samples_dir)
        .with_context(|| format!("{}: cannot create", samples_dir.display()))?;
    let (train_set, val_set) = open_data(cfg, quiet)?;
    if cfg.losses.iter().all(|t| t == TableTerm::Segmentation)
        && extra.is_empty()
        && !train_set.has_labels()
    {
        bail!(
            "--losses {}: the training data has no semantic labels, so L_seg is 0 and there is nothing to train on",
            cfg.losses
        );
    }

    let model = initial_model(cfg)?;
    tensor::device::check_available(cfg.device)
        .map_err(|e| anyhow::anyhow!("--device {}: {e}", cfg.device))?;
    model.to_device(cfg.device);
    if let (Some(init), None) = (&cfg.init, resume) {
        crate::weights::init_from(init, &model, cfg.preset)?;
    }
    let mut adam = optimizer(cfg, &model);
    let start = match resume {
        Some(p) => {
            let mut r = checkpoints::resume(p, &model, &mut adam, cfg)?;
            if let Some(why) = &r.unreadable {
                eprintln!(
                    "warning: {}: the checkpoint's settings cannot be read ({why}); not compared with this run's",
                    p.display()
                );
            }
            r.changed
                .extend(extra_terms_change(&extra_weights, &r.extra_terms));
            if !r.changed.is_empty() {
                eprintln!(
                    "warning: {}: resuming with other settings than the checkpoint's run: {}",
                    p.display(),
                    r.changed.join("; ")
                );
            }
            r.step
        }
        None => 0,
    };
    // At `start == steps` only the final validation and summary are left
    // (a run killed after its last checkpoint).
    if start > cfg.steps {
        bail!(
            "{}: checkpoint is already at step {start}, past --steps {}",
            resume.unwrap().display(),
            cfg.steps
        );
    }
    let replicas = Replicas::start(
        cfg,
        &loss,
        &model,
        &mut adam,
        default_threads(cfg.parallel.replicas),
    )?;
    let mut log = Log::open(&cfg.out, resume.map(|_| start))?;
    let maxdisp = cfg.model_config().maxdisp as f32;

    // Sample k of the run is the same whether or not the run was resumed
    // (with as many replicas: each step takes one sample per replica).
    let mut loader = Loader::new(
        Arc::clone(&train_set),
        LoaderConfig {
            crop: Some(cfg.crop),
            seed: cfg.seed,
            shuffle: true,
            workers: cfg.workers,
            start: start as usize * replicas.count(),
            ..Default::default()
        },
    )?;

    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.steps)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:25} {pos}/{len} {msg} [{elapsed_precise}<{eta_precise}, {per_sec}]",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(start);
    let validate = |step: u64, pairs: usize, post: bool, log: &mut Log| -> Result<EvalReport> {
        let n = val_set.len().min(pairs);
        let mut first = true;
        let report = evaluate(&model, val_set.as_ref(), 0..n, post, |s, p| {
            if first {
                first = false;
                write_samples(&samples_dir, step, s, p, maxdisp)?;
            }
            Ok(())
        })?;
        model.train();
        let rec = validation_record(step, &report);
        bar.println(format!("step {step}: validation {}", describe(&rec)));
        log.push(Record::Validation(rec))?;
        plot(&cfg.out, log)?;
        Ok(report)
    };
    if start == 0 && !val_set.is_empty() {
        validate(0, cfg.val_pairs, false, &mut log)?;
    }

    model.train();
    let mut last_ckpt = resume.map(Path::to_path_buf);
    let mut step_seconds = 0.0;
    for step in start + 1..=cfg.steps {
        let t0 = Instant::now();
        let samples = (0..replicas.count())
            .map(|_| Ok(loader.next().context("the data loader stopped")??))
            .collect::<Result<Vec<_>>>()?;
        let StepOutcome {
            loss,
            terms: values,
            problem,
        } = replicas
            .step(&model, samples)
            .with_context(|| format!("step {step}"))?;
        let skipped = problem.is_some();
        if let Some(what) = problem {
            if !cfg.skip_nonfinite {
                bail!("step {step}: {what}; stopped before the optimiser step (no checkpoint written with it). Pass --skip-nonfinite to skip such batches.");
            }
            bar.println(format!(
                "step {step}: {what}; batch skipped (--skip-nonfinite)"
            ));
        } else {
            adam.step();
        }
        adam.zero_grad();
        let seconds = t0.elapsed().as_secs_f64();
        step_seconds += seconds;
        log.push(Record::Step(StepRecord {
            step,
            loss,
            terms: values.clone(),
            lr: adam.lr(),
            seconds,
            skipped,
        }))?;
        bar.set_message(progress_message(loss, &values, extra));
        bar.set_position(step);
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
            validate(step, cfg.val_pairs, false, &mut log)?;
        }
        if step % cfg.checkpoint_every == 0 || step == cfg.steps {
            last_ckpt = Some(checkpoints::save(
                &cfg.out,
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
        validate(cfg.steps, usize::MAX, true, &mut log)?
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
    let path = cfg.out.join("summary.json");
    layers::write_atomic(&path, serde_json::to_string_pretty(&summary)?.as_bytes())?;
    let eval_path = cfg.out.join("validation.json");
    layers::write_atomic(
        &eval_path,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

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

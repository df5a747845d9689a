//! The run's checkpoints: `checkpoints/step-NNNNNNN.safetensors` in the
//! output folder, model + Adam state + the step and configuration in the
//! metadata, written atomically; the oldest beyond `keep` are deleted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use layers::checkpoint::{self, Checkpoint};
use layers::optim::Adam;

use crate::loss::{LossSet, LossWeights, OccludedPhotometric, TableTerm};
use crate::model::DispSegNet;

use super::config::TrainConfig;

pub const STEP_KEY: &str = "step";
pub const CONFIG_KEY: &str = "train_config";
pub const PRESET_KEY: &str = "preset";
/// The extra loss terms of the run (those given to `train_with` beside
/// the built-in ones) and their weights, as a JSON object.
pub const EXTRA_TERMS_KEY: &str = "extra_loss_terms";
/// The run the checkpoint belongs to (see [`claim`]).
pub const RUN_KEY: &str = "run";

fn folder(out: &Path) -> PathBuf {
    out.join("checkpoints")
}

fn file_step(p: &Path) -> Option<u64> {
    let name = p.file_name()?.to_str()?;
    name.strip_prefix("step-")?
        .strip_suffix(".safetensors")?
        .parse()
        .ok()
}

/// The checkpoints of a run folder, oldest first.
pub fn list(out: &Path) -> Vec<(u64, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(folder(out)) else {
        return Vec::new();
    };
    let mut found: Vec<(u64, PathBuf)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| file_step(&p).map(|s| (s, p)))
        .collect();
    found.sort();
    found
}

/// A fresh run (no `--resume`) must not write over another run's
/// checkpoints and log: refuse an output folder that holds checkpoints.
fn refuse_existing_run(out: &Path) -> Result<()> {
    if let Some((_, newest)) = list(out).last() {
        bail!(
            "out {} (train --out): already holds a run ({}); continue it, resuming from {} (train --resume), or choose another out folder",
            out.display(),
            newest.strip_prefix(out).unwrap_or(newest).display(),
            newest.display()
        );
    }
    Ok(())
}

/// Delete the temporary files of saves that killed runs of this host
/// left behind (`step-N.safetensors.tmp-<host>-<pid>-<n>`, see
/// `layers::write_atomic`); a live writer's stay.
fn remove_partial_saves(dir: &Path) {
    layers::remove_dead_temporaries(dir, |target| file_step(Path::new(target)).is_some());
}

/// A new run's identifier (its host, process and start time), recorded
/// in its checkpoints under [`RUN_KEY`] and kept by its resumes.
fn new_run_id() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    format!(
        "{}-{}-{}",
        host.trim(),
        std::process::id(),
        since.as_nanos()
    )
}

/// The step the checkpoint at `path` (of metadata `meta`) was saved at;
/// an error if it is no training checkpoint.
fn saved_step(path: &Path, meta: &BTreeMap<String, String>) -> Result<u64> {
    meta.get(STEP_KEY)
        .and_then(|s| s.parse().ok())
        .with_context(|| {
            format!(
                "{}: not a training checkpoint (no '{STEP_KEY}' in its metadata)",
                path.display()
            )
        })
}

/// The run the checkpoint at `path` records, if it records one
/// (checkpoints written before runs had identifiers do not).
fn run_of(path: &Path) -> Result<Option<String>> {
    Ok(Checkpoint::read(path)?.metadata().get(RUN_KEY).cloned())
}

/// The identifier of the run that writes into `out`: a new one for a
/// fresh run (refused where `out` holds a run already), else the run the
/// checkpoint `resume` records. A resume from a checkpoint that does not
/// lie in `out` is refused where `out` holds checkpoints of another run
/// (or of a run that records none): it would cut that run's log back and
/// delete its checkpoints.
pub fn claim(out: &Path, resume: Option<&Path>) -> Result<String> {
    let Some(checkpoint) = resume else {
        refuse_existing_run(out)?;
        return Ok(new_run_id());
    };
    // Not a training checkpoint: said so before any folder is compared.
    let meta = Checkpoint::read(checkpoint)?.metadata();
    saved_step(checkpoint, &meta)?;
    let id = meta.get(RUN_KEY).cloned();
    let here = |p: &Path| p.parent().and_then(|d| d.canonicalize().ok());
    let lies_in_out = here(checkpoint).is_some_and(|d| Some(d) == folder(out).canonicalize().ok());
    if let (false, Some((_, newest))) = (lies_in_out, list(out).last()) {
        let theirs = run_of(newest)?;
        if id.is_none() || theirs != id {
            bail!(
                "out {} (train --out): holds another run ({}) than the one of {}; resume into another out folder",
                out.display(),
                newest.display(),
                checkpoint.display()
            );
        }
    }
    Ok(id.unwrap_or_else(new_run_id))
}

/// Save after `step` steps of the run `run` (see [`claim`]), recording
/// `extra_terms` (the run's extra loss terms and their weights); then
/// delete all but the newest `keep` (and what killed saves left behind).
pub fn save(
    out: &Path,
    run: &str,
    model: &DispSegNet,
    adam: &Adam,
    cfg: &TrainConfig,
    extra_terms: &LossWeights,
    step: u64,
) -> Result<PathBuf> {
    let dir = folder(out);
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("{}: cannot create folder", dir.display()))?;
    let path = dir.join(format!("step-{step:07}.safetensors"));
    let mut meta = BTreeMap::new();
    meta.insert(STEP_KEY.to_string(), step.to_string());
    meta.insert(RUN_KEY.to_string(), run.to_string());
    meta.insert(PRESET_KEY.to_string(), cfg.preset.to_string());
    meta.insert(CONFIG_KEY.to_string(), serde_json::to_string(cfg)?);
    let extra: BTreeMap<&str, f64> = extra_terms.iter().collect();
    meta.insert(EXTRA_TERMS_KEY.to_string(), serde_json::to_string(&extra)?);
    checkpoint::save(&path, model, Some(adam), &meta)?;
    remove_partial_saves(&dir);
    let all = list(out);
    for (_, old) in all
        .iter()
        .take(all.len().saturating_sub(cfg.keep_checkpoints))
    {
        std::fs::remove_file(old)
            .with_context(|| format!("{}: cannot delete old checkpoint", old.display()))?;
    }
    Ok(path)
}

/// What a resumed run continues from.
pub struct Resumed {
    /// The step the checkpoint was taken after.
    pub step: u64,
    /// The settings that shape learning in which this run differs from the
    /// checkpoint's ("lr: 0.5 here, 0.0001 in the checkpoint"); allowed
    /// (one may lower the rate on purpose), but worth saying.
    pub changed: Vec<String>,
    /// Why the checkpoint's settings could not be compared with this run's
    /// (they are missing or cannot be read), if they could not.
    pub unreadable: Option<String>,
    /// The extra loss terms the checkpoint's run trained with (none for a
    /// checkpoint that does not record them).
    pub extra_terms: LossWeights,
}

/// The configuration keys whose change alters what a resumed run learns
/// (the others, such as the step count, intervals, workers or device, may
/// change freely).
const LEARNING_KEYS: [&str; 15] = [
    "data",
    "synth_count",
    "synth_size",
    "synth_dir",
    "crop",
    "lr",
    "lr_halve_every",
    "seed",
    "data_seed",
    "weights",
    "losses",
    "occlusion_mask",
    "parallel",
    "maxdisp",
    "refine_image",
];

/// The switches that checkpoints written before `--losses` record instead
/// of the term list.
const SWITCHES_BEFORE_LOSSES: [&str; 3] = ["no_smoothness", "no_segmentation", "no_refine"];

/// What a checkpoint records of its run: its settings in today's keys,
/// notes on what could not be carried over, and the run's extra loss
/// terms with their weights.
#[derive(Clone, Debug, PartialEq)]
pub struct SavedRun {
    pub config: TrainConfig,
    pub notes: Vec<String>,
    pub extra_terms: LossWeights,
}

/// The run a checkpoint's metadata records (the one reader of it: `train
/// --resume`, the weights loader and `audit --checkpoint` all read it
/// here); `None` where it records no settings (a network saved without
/// them, or a PyTorch state_dict), or why what it records cannot be read.
pub fn saved_run(meta: &BTreeMap<String, String>) -> Result<Option<SavedRun>, String> {
    let Some(saved) = meta.get(CONFIG_KEY) else {
        return Ok(None);
    };
    let mut extra_terms = LossWeights::empty();
    if let Some(json) = meta.get(EXTRA_TERMS_KEY) {
        let recorded: BTreeMap<String, f64> = serde_json::from_str(json)
            .map_err(|e| format!("its '{EXTRA_TERMS_KEY}' is not an object of weights: {e}"))?;
        for (name, w) in recorded {
            extra_terms.set(&name, w);
        }
    }
    let (config, notes) = saved_config(saved, &mut extra_terms)?;
    Ok(Some(SavedRun {
        config,
        notes,
        extra_terms,
    }))
}

/// The run recorded in the checkpoint at `path` (see [`saved_run`]).
pub fn read_saved_run(path: &Path) -> Result<Option<SavedRun>> {
    let ckpt = Checkpoint::read(path)?;
    saved_run(&ckpt.metadata())
        .map_err(|why| anyhow::anyhow!("{}: its settings cannot be read: {why}", path.display()))
}

/// A checkpoint's configuration (its JSON metadata) in today's keys, with
/// what could not be carried over. A configuration written before
/// `--losses` has its three switches mapped to the terms they trained on:
/// `--no-smoothness` and `--no-segmentation` map exactly, but `--no-refine`
/// then kept L_ref on D_init, which no term list says; it maps to today's
/// `--no-refine` (the same network, without L_ref), and the note says so.
/// One written before the occlusion mask was a setting, by a run of
/// `--occlusion-mask`, recorded the masked terms among `extra` and left
/// the photometric terms they stand for out of its terms: they become
/// the setting again (and leave `extra`). Keys of later settings take
/// their defaults.
fn saved_config(
    saved: &str,
    extra: &mut LossWeights,
) -> Result<(TrainConfig, Vec<String>), String> {
    let mut v: serde_json::Value =
        serde_json::from_str(saved).map_err(|e| format!("not JSON: {e}"))?;
    let m = v
        .as_object_mut()
        .ok_or_else(|| "not a JSON object".to_string())?;
    let mut notes = Vec::new();
    if !m.contains_key("losses") {
        let [ns, nseg, nref] =
            SWITCHES_BEFORE_LOSSES.map(|k| m.get(k).and_then(|b| b.as_bool()).unwrap_or(false));
        if nref {
            notes.push(
                "--no-refine: the checkpoint's run (written before --losses) kept L_ref on D_init; \
                 today's --no-refine drops L_ref, so the objective changes"
                    .to_string(),
            );
        }
        let losses = crate::loss::LossSet::all().without(ns, nseg, nref);
        m.insert("losses".into(), losses.to_string().into());
    }
    for k in SWITCHES_BEFORE_LOSSES {
        m.remove(k);
    }
    let masked_as_extra = !m.contains_key("occlusion_mask");
    let mut cfg: TrainConfig = serde_json::from_value(v).map_err(|e| e.to_string())?;
    if masked_as_extra {
        let masked: Vec<(String, TableTerm)> = extra
            .iter()
            .filter_map(|(n, _)| OccludedPhotometric::stands_for(n).map(|t| (n.to_string(), t)))
            .collect();
        if !masked.is_empty() {
            cfg.occlusion_mask = true;
            let terms: Vec<TableTerm> = cfg
                .losses
                .iter()
                .chain(masked.iter().map(|(_, t)| *t))
                .collect();
            cfg.losses = LossSet::of(&terms);
            for (name, _) in &masked {
                extra.remove(name);
            }
        }
    }
    Ok((cfg, notes))
}

/// The learning settings of `cfg` that differ from `saved`'s (its
/// relative paths taken from the working folder, as a resume that does
/// not give them does), and `saved`'s notes.
fn changed_settings(saved: &SavedRun, cfg: &TrainConfig) -> Result<Vec<String>, String> {
    let (then, now) = (
        serde_json::to_value(saved.config.absolute().map_err(|e| e.to_string())?)
            .map_err(|e| e.to_string())?,
        serde_json::to_value(cfg).map_err(|e| e.to_string())?,
    );
    let mut changed: Vec<String> = LEARNING_KEYS
        .iter()
        .filter_map(|k| {
            let (a, b) = (now.get(*k)?, then.get(*k)?);
            (a != b).then(|| format!("{k}: {a} here, {b} in the checkpoint"))
        })
        .collect();
    changed.extend(saved.notes.iter().cloned());
    Ok(changed)
}

/// Load a checkpoint written by `save` into `model` and `adam`. A
/// checkpoint of another preset is refused before anything is loaded.
pub fn resume(
    path: &Path,
    model: &DispSegNet,
    adam: &mut Adam,
    cfg: &TrainConfig,
) -> Result<Resumed> {
    let ckpt = Checkpoint::read(path)?;
    let meta = ckpt.metadata();
    if let Some(p) = meta.get(PRESET_KEY) {
        if *p != cfg.preset.to_string() {
            bail!(
                "{}: checkpoint of preset '{p}', but this run is '{}' (--preset)",
                path.display(),
                cfg.preset
            );
        }
    }
    let step = saved_step(path, &meta)?;
    let saved = saved_run(&meta);
    let compared = match &saved {
        Ok(Some(run)) => changed_settings(run, cfg),
        Ok(None) => Err(format!("no '{CONFIG_KEY}' in its metadata")),
        Err(why) => Err(why.clone()),
    };
    let extra_terms = match saved {
        Ok(Some(run)) => run.extra_terms,
        _ => LossWeights::empty(),
    };
    ckpt.load_module(model, true)?;
    ckpt.load_optimizer(adam)?;
    let (changed, unreadable) = match compared {
        Ok(changed) => (changed, None),
        Err(why) => (Vec::new(), Some(why)),
    };
    Ok(Resumed {
        step,
        changed,
        unreadable,
        extra_terms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run of a checkpoint whose settings are `config` (JSON), or why
    /// they cannot be read.
    fn saved(config: &str, extra: &str) -> Result<SavedRun, String> {
        let meta = BTreeMap::from([
            (CONFIG_KEY.to_string(), config.to_string()),
            (EXTRA_TERMS_KEY.to_string(), extra.to_string()),
        ]);
        saved_run(&meta).map(|r| r.expect("settings recorded"))
    }

    /// What a resume with `cfg` (its paths made absolute, as a run makes
    /// them) warns of against a checkpoint whose settings are `config`.
    fn warned(config: &str, cfg: &TrainConfig) -> Result<Vec<String>, String> {
        changed_settings(&saved(config, "{}").unwrap(), &cfg.absolute().unwrap())
    }

    #[test]
    fn every_learning_key_names_a_setting_and_a_change_is_reported() {
        // A renamed field would otherwise stop being compared, silently.
        let cfg = TrainConfig::default();
        let fields = serde_json::to_value(&cfg).unwrap();
        for k in LEARNING_KEYS {
            assert!(fields.get(k).is_some(), "'{k}' is not a TrainConfig field");
        }
        let saved = serde_json::to_string(&cfg).unwrap();
        assert!(warned(&saved, &cfg).unwrap().is_empty());
        let faster = TrainConfig {
            lr: cfg.lr * 2.0,
            ..cfg.clone()
        };
        let changed = warned(&saved, &faster).unwrap();
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(changed[0].starts_with("lr: "), "{changed:?}");
    }

    /// A configuration as `train` wrote it before `--losses`: the three
    /// ablation switches instead of the term list.
    fn before_losses(no_smoothness: bool, no_segmentation: bool, no_refine: bool) -> String {
        let mut v = serde_json::to_value(TrainConfig::default()).unwrap();
        let m = v.as_object_mut().unwrap();
        m.remove("losses");
        m.insert("no_smoothness".into(), no_smoothness.into());
        m.insert("no_segmentation".into(), no_segmentation.into());
        m.insert("no_refine".into(), no_refine.into());
        v.to_string()
    }

    #[test]
    fn a_checkpoint_from_before_losses_is_compared_by_its_terms() {
        let with = |losses: &str| TrainConfig {
            losses: losses.parse().unwrap(),
            ..TrainConfig::default()
        };
        // --no-smoothness then is the same terms as --no-smoothness now.
        let saved = before_losses(true, false, false);
        let same = with("init.p,init.c,init.r,ref.p,ref.c,seg");
        assert_eq!(warned(&saved, &same), Ok(Vec::new()));
        let changed = warned(&saved, &TrainConfig::default()).unwrap();
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(changed[0].starts_with("losses: "), "{changed:?}");
        // --no-refine then kept L_ref on D_init; now it drops L_ref.
        let saved = before_losses(false, false, true);
        let changed = warned(&saved, &with("init.p,init.c,init.r,seg")).unwrap();
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(
            changed[0].contains("--no-refine") && changed[0].contains("L_ref"),
            "{changed:?}"
        );
    }

    #[test]
    fn a_live_writers_partial_save_is_left_alone() {
        let out = std::env::temp_dir().join(format!("dsn-live-save-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(folder(&out)).unwrap();
        // Another process, still running, in the middle of its save.
        let mut writer = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let partial = folder(&out).join(format!("step-0000001.safetensors.tmp-{}-0", writer.id()));
        std::fs::write(&partial, b"half").unwrap();
        let cfg = TrainConfig::default();
        let model = crate::model::DispSegNet::preset(cfg.preset, 0);
        let adam = super::super::replicas::optimizer(&cfg, &model);
        save(&out, "a run", &model, &adam, &cfg, &LossWeights::empty(), 2).unwrap();
        let kept = partial.is_file();
        writer.kill().unwrap();
        writer.wait().unwrap();
        std::fs::remove_dir_all(&out).unwrap();
        assert!(kept, "a live writer's partial save was deleted");
    }

    #[test]
    fn an_occlusion_mask_run_recorded_as_extra_terms_is_read_as_the_setting() {
        // As `train --occlusion-mask` recorded a run before the mask was a
        // setting: the photometric terms left out, the masked ones extra.
        let mut v = serde_json::to_value(TrainConfig::default()).unwrap();
        let m = v.as_object_mut().unwrap();
        m.remove("occlusion_mask");
        m.insert("losses".into(), "init.c,ref.p,ref.c".into());
        let extra = r#"{"census": 0.5, "ref.occluded_photometric.left": 0.56, "ref.occluded_photometric.right": 0.56}"#;
        let run = saved(&v.to_string(), extra).unwrap();
        assert!(run.config.occlusion_mask);
        assert_eq!(run.config.losses.to_string(), "init.c,ref.p,ref.c");
        let names: Vec<&str> = run.extra_terms.iter().map(|(n, _)| n).collect();
        assert_eq!(names, ["census"]);
        let loss = run.config.loss().unwrap();
        assert_eq!(
            loss.weights().get("ref.occluded_photometric.right"),
            Some(0.7 * 0.8)
        );
        // Today's record of the setting is read as it is.
        let cfg = TrainConfig {
            occlusion_mask: true,
            ..TrainConfig::default()
        };
        let run = saved(&serde_json::to_string(&cfg).unwrap(), "{}").unwrap();
        assert_eq!(run.config, cfg);
    }

    #[test]
    fn unreadable_settings_are_said_to_be_unreadable() {
        let why = saved("{\"lr\": 0.1,", "{}").unwrap_err();
        assert!(why.contains("not JSON"), "{why}");
        let why = saved("{\"lr\": 0.1}", "{}").unwrap_err();
        assert!(why.contains("missing field"), "{why}");
        let cfg = serde_json::to_string(&TrainConfig::default()).unwrap();
        let why = saved(&cfg, "[1]").unwrap_err();
        assert!(why.contains(EXTRA_TERMS_KEY), "{why}");
    }
}

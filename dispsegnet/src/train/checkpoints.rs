//! The run's checkpoints: `checkpoints/step-NNNNNNN.safetensors` in the
//! output folder, model + Adam state + the step and configuration in the
//! metadata, written atomically; the oldest beyond `keep` are deleted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use layers::checkpoint::{self, Checkpoint};
use layers::optim::Adam;

use crate::loss::LossWeights;
use crate::model::DispSegNet;

use super::config::TrainConfig;

pub const STEP_KEY: &str = "step";
pub const CONFIG_KEY: &str = "train_config";
pub const PRESET_KEY: &str = "preset";
/// The extra loss terms of the run (those given to `train_with` beside
/// the built-in ones) and their weights, as a JSON object.
pub const EXTRA_TERMS_KEY: &str = "extra_loss_terms";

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
pub fn refuse_existing_run(out: &Path) -> Result<()> {
    if let Some((_, newest)) = list(out).last() {
        bail!(
            "--out {}: already holds a run ({}); continue it with --resume {}, or choose another --out",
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

/// Save after `step` steps, recording `extra_terms` (the run's extra loss
/// terms and their weights); then delete all but the newest `keep` (and
/// what killed saves left behind).
pub fn save(
    out: &Path,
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
const LEARNING_KEYS: [&str; 13] = [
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
    "parallel",
    "maxdisp",
];

/// The switches that checkpoints written before `--losses` record instead
/// of the term list.
const SWITCHES_BEFORE_LOSSES: [&str; 3] = ["no_smoothness", "no_segmentation", "no_refine"];

/// A checkpoint's configuration (its JSON metadata) in today's keys, with
/// what could not be carried over. A configuration written before
/// `--losses` has its three switches mapped to the terms they trained on:
/// `--no-smoothness` and `--no-segmentation` map exactly, but `--no-refine`
/// then kept L_ref on D_init, which no term list says; it maps to today's
/// `--no-refine` (the same network, without L_ref), and the note says so.
/// Keys of later settings take their defaults.
pub fn saved_config(saved: &str) -> Result<(TrainConfig, Vec<String>), String> {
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
    let cfg = serde_json::from_value(v).map_err(|e| e.to_string())?;
    Ok((cfg, notes))
}

/// The learning settings of `cfg` that differ from `saved` (a checkpoint's
/// configuration as JSON), or why `saved` cannot be read.
fn changed_settings(saved: &str, cfg: &TrainConfig) -> Result<Vec<String>, String> {
    let (saved, notes) = saved_config(saved)?;
    let (saved, now) = (
        serde_json::to_value(saved).map_err(|e| e.to_string())?,
        serde_json::to_value(cfg).map_err(|e| e.to_string())?,
    );
    let mut changed: Vec<String> = LEARNING_KEYS
        .iter()
        .filter_map(|k| {
            let (a, b) = (now.get(*k)?, saved.get(*k)?);
            (a != b).then(|| format!("{k}: {a} here, {b} in the checkpoint"))
        })
        .collect();
    changed.extend(notes);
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
    let step: u64 = meta
        .get(STEP_KEY)
        .and_then(|s| s.parse().ok())
        .with_context(|| {
            format!(
                "{}: not a training checkpoint (no '{STEP_KEY}' in its metadata)",
                path.display()
            )
        })?;
    let compared = match meta.get(CONFIG_KEY) {
        Some(saved) => changed_settings(saved, cfg),
        None => Err(format!("no '{CONFIG_KEY}' in its metadata")),
    };
    let mut extra_terms = LossWeights::empty();
    if let Some(json) = meta.get(EXTRA_TERMS_KEY) {
        let recorded: BTreeMap<String, f64> = serde_json::from_str(json).with_context(|| {
            format!(
                "{}: its '{EXTRA_TERMS_KEY}' is not an object of weights",
                path.display()
            )
        })?;
        for (name, w) in recorded {
            extra_terms.set(&name, w);
        }
    }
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

    #[test]
    fn every_learning_key_names_a_setting_and_a_change_is_reported() {
        // A renamed field would otherwise stop being compared, silently.
        let cfg = TrainConfig::default();
        let fields = serde_json::to_value(&cfg).unwrap();
        for k in LEARNING_KEYS {
            assert!(fields.get(k).is_some(), "'{k}' is not a TrainConfig field");
        }
        let saved = serde_json::to_string(&cfg).unwrap();
        assert!(changed_settings(&saved, &cfg).unwrap().is_empty());
        let faster = TrainConfig {
            lr: cfg.lr * 2.0,
            ..cfg.clone()
        };
        let changed = changed_settings(&saved, &faster).unwrap();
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
        assert_eq!(changed_settings(&saved, &same), Ok(Vec::new()));
        let changed = changed_settings(&saved, &TrainConfig::default()).unwrap();
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(changed[0].starts_with("losses: "), "{changed:?}");
        // --no-refine then kept L_ref on D_init; now it drops L_ref.
        let saved = before_losses(false, false, true);
        let changed = changed_settings(&saved, &with("init.p,init.c,init.r,seg")).unwrap();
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
        save(&out, &model, &adam, &cfg, &LossWeights::empty(), 2).unwrap();
        let kept = partial.is_file();
        writer.kill().unwrap();
        writer.wait().unwrap();
        std::fs::remove_dir_all(&out).unwrap();
        assert!(kept, "a live writer's partial save was deleted");
    }

    #[test]
    fn unreadable_settings_are_said_to_be_unreadable() {
        let why = changed_settings("{\"lr\": 0.1,", &TrainConfig::default()).unwrap_err();
        assert!(why.contains("not JSON"), "{why}");
        let why = changed_settings("{\"lr\": 0.1}", &TrainConfig::default()).unwrap_err();
        assert!(why.contains("missing field"), "{why}");
    }
}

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

/// Delete the temporary files of saves that a killed run left behind
/// (`step-N.safetensors.tmp-PID`; see `layers::write_atomic`).
fn remove_partial_saves(dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for p in entries.filter_map(|e| e.ok().map(|e| e.path())) {
        let partial = p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with("step-") && n.contains(".safetensors.tmp-"));
        if partial {
            std::fs::remove_file(&p)
                .with_context(|| format!("{}: cannot delete a partial save", p.display()))?;
        }
    }
    Ok(())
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
    remove_partial_saves(&dir)?;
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

/// The learning settings of `cfg` that differ from `saved` (a checkpoint's
/// configuration as JSON); none where `saved` cannot be read.
fn changed_settings(saved: &str, cfg: &TrainConfig) -> Vec<String> {
    let (Ok(saved), Ok(now)) = (
        serde_json::from_str::<serde_json::Value>(saved),
        serde_json::to_value(cfg),
    ) else {
        return Vec::new();
    };
    LEARNING_KEYS
        .iter()
        .filter_map(|k| {
            let (a, b) = (now.get(*k)?, saved.get(*k)?);
            (a != b).then(|| format!("{k}: {a} here, {b} in the checkpoint"))
        })
        .collect()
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
    let changed = meta
        .get(CONFIG_KEY)
        .map_or_else(Vec::new, |saved| changed_settings(saved, cfg));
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
    Ok(Resumed {
        step,
        changed,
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
        assert!(changed_settings(&saved, &cfg).is_empty());
        let faster = TrainConfig {
            lr: cfg.lr * 2.0,
            ..cfg.clone()
        };
        let changed = changed_settings(&saved, &faster);
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(changed[0].starts_with("lr: "), "{changed:?}");
    }
}

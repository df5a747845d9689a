//! One run of the ablation in its folder: refuse a folder of other
//! settings (finished or not), train or resume, then measure the final
//! network on the validation pairs and keep the measurement beside the run
//! (`ablation-run.json`), so that a finished run needs neither training
//! nor its checkpoints again.

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use layers::checkpoint::Checkpoint;
use layers::Module;
use serde::{Deserialize, Serialize};

use super::measure::{measure, Measurement};
use crate::data::synth::{SynthConfig, SynthDataset};
use crate::data::{Dataset, Split};
use crate::train::{checkpoints, open_split, train_with, DataSource, Progress, TrainConfig};
use crate::weights::load_model;

/// The file of a measured run in its folder.
pub const RUN_FILE: &str = "ablation-run.json";

/// The settings of a run that the ablation's table depends on: a folder
/// whose run differs in any is refused.
pub const COMPARED: [&str; 12] = [
    "steps",
    "data",
    "crop",
    "preset",
    "losses",
    "seed",
    "data_seed",
    "synth_count",
    "synth_size",
    "weights",
    "lr",
    "lr_halve_every",
];

/// What `ablation-run.json` holds: the settings the run trained with and
/// what it measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunRecord {
    pub config: serde_json::Value,
    pub measurement: Measurement,
}

/// The pairs every run of one data seed is measured on.
pub struct ValidationSet {
    pub pairs: Arc<dyn Dataset>,
    /// Which pairs, in words (two measurements on the same words are of
    /// the same pairs).
    pub source: String,
}

/// The validation pairs of `cfg`'s data. Generated scenes: `count` pairs
/// (default: the folder's validation split, its last fifth) from the start
/// of the validation split on; pairs past the folder's end are generated
/// here, from the same scene seed, and were never trained on. Other data:
/// the validation split.
pub fn validation_set(cfg: &TrainConfig, count: Option<usize>) -> Result<ValidationSet> {
    if cfg.data != DataSource::Synthetic {
        if let Some(n) = count {
            bail!("--val-count {n}: only for --data synthetic (a data folder validates on its own validation split)");
        }
        let pairs: Arc<dyn Dataset> = open_split(cfg, Split::Val, true)?.into();
        let source = pairs.source();
        return Ok(ValidationSet { pairs, source });
    }
    let split = Split::Val.range(cfg.synth_count);
    let count = count.unwrap_or(split.len());
    if count == 0 {
        bail!("--val-count 0: nothing to measure on");
    }
    let (h, w) = cfg.synth_size;
    let seed = cfg.scene_seed();
    let source = format!("scene seed {seed}: {}", generated_pairs(cfg, count));
    let pairs = SynthDataset {
        cfg: SynthConfig::new(h, w),
        seed,
        offset: split.start as u64,
        count,
    };
    Ok(ValidationSet {
        pairs: Arc::new(pairs),
        source,
    })
}

/// Which generated pairs `validation_set` measures on, for any scene seed.
pub fn generated_pairs(cfg: &TrainConfig, count: usize) -> String {
    let split = Split::Val.range(cfg.synth_count);
    let (h, w) = cfg.synth_size;
    let end = split.start + count - 1;
    if count > split.len() {
        format!(
            "{count} generated pairs ({h}x{w}) numbers {} to {end} (the training folder's validation split of {}, then {} after the folder's end, never trained on)",
            split.start,
            split.len(),
            count - split.len()
        )
    } else {
        format!(
            "{count} generated pairs ({h}x{w}) numbers {} to {end} (of the training folder's validation split)",
            split.start
        )
    }
}

/// The compared settings in which `saved` (a run's configuration as JSON)
/// differs from `cfg`; a setting `saved` lacks (one older than it) counts
/// as null, which an optional setting left out is.
pub fn differing(saved: &serde_json::Value, cfg: &TrainConfig) -> Result<Vec<&'static str>> {
    // A run records its paths absolute (`train_with` makes them so); a
    // record of an older build has them as given.
    let (now, absolute) = (
        serde_json::to_value(cfg)?,
        serde_json::to_value(cfg.absolute()?)?,
    );
    let null = serde_json::Value::Null;
    Ok(COMPARED
        .into_iter()
        .filter(|k| {
            let then = saved.get(*k).unwrap_or(&null);
            [&now, &absolute]
                .iter()
                .all(|v| then != v.get(*k).unwrap_or(&null))
        })
        .collect())
}

fn read_record(path: &Path) -> Result<RunRecord> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: not what `ablation` writes; delete it to measure this run again",
            path.display()
        )
    })
}

/// The training configuration a checkpoint recorded.
fn checkpoint_config(path: &Path) -> Result<serde_json::Value> {
    let ckpt = Checkpoint::read(path).map_err(|e| {
        anyhow::anyhow!(
            "{}: cannot read this checkpoint ({e}); delete it, or its run folder, to train the run again",
            path.display()
        )
    })?;
    let meta = ckpt.metadata();
    let config = meta.get(checkpoints::CONFIG_KEY).with_context(|| {
        format!(
            "{}: a checkpoint without its training configuration, not one of `ablation`'s runs",
            path.display()
        )
    })?;
    serde_json::from_str(config)
        .with_context(|| format!("{}: its training configuration is not JSON", path.display()))
}

/// Train (or resume, or skip) the run of `cfg` and measure it on
/// `validation`; the measurement is kept in the run's folder. With `train`
/// None nothing is trained: a run not finished gives None.
pub fn run(
    cfg: &TrainConfig,
    validation: &ValidationSet,
    train: Option<Progress>,
) -> Result<Option<Measurement>> {
    let dir = &cfg.out;
    let record_path = dir.join(RUN_FILE);
    let record = record_path
        .is_file()
        .then(|| read_record(&record_path))
        .transpose()?;
    let newest = checkpoints::list(dir).pop().map(|(_, p)| p);
    // A measured run is finished, also where only its record came back
    // (a run folder copied from another machine without its checkpoints).
    let trained = record.is_some() || dir.join("summary.json").is_file();
    let saved = match (&record, &newest) {
        (Some(r), _) => Some(r.config.clone()),
        (None, Some(ckpt)) => Some(checkpoint_config(ckpt)?),
        (None, None) if trained => bail!(
            "{}: a finished run without its checkpoint or {RUN_FILE}; delete the folder to train it again",
            dir.display()
        ),
        (None, None) => None,
    };
    if let Some(saved) = saved {
        let differs = differing(&saved, cfg)?;
        if !differs.is_empty() {
            bail!(
                "{}: holds a {} run with other settings ({}) than this ablation's; give another --out",
                dir.display(),
                if trained { "finished" } else { "half-done" },
                differs.join(", ")
            );
        }
    }
    if !trained {
        let Some(progress) = train else {
            return Ok(None);
        };
        train_with(
            cfg,
            newest.as_deref(),
            progress,
            &crate::loss::Loss::default(),
        )?;
    }
    if let Some(r) = record.filter(|r| r.measurement.source == validation.source) {
        return Ok(Some(r.measurement));
    }
    let Some((_, last)) = checkpoints::list(dir).pop() else {
        bail!(
            "{}: measured on other pairs than this ablation's, and its checkpoint, needed to measure it again, is gone",
            record_path.display()
        );
    };
    let model = load_model(&last, Some(cfg.preset))?;
    tensor::device::check_available(cfg.device)
        .map_err(|e| anyhow::anyhow!("--device {}: {e}", cfg.device))?;
    model.to_device(cfg.device);
    let measurement = measure(&model, validation.pairs.as_ref(), validation.source.clone())?;
    let record = RunRecord {
        config: serde_json::to_value(cfg)?,
        measurement,
    };
    layers::write_atomic(
        &record_path,
        serde_json::to_string_pretty(&record)?.as_bytes(),
    )?;
    Ok(Some(record.measurement))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_differs_in_the_settings_named_and_an_older_run_lacks_none() {
        let cfg = TrainConfig::default();
        let mut saved = serde_json::to_value(&cfg).unwrap();
        assert!(differing(&saved, &cfg).unwrap().is_empty());
        // From before the seeds were split: no data_seed, the same run.
        saved.as_object_mut().unwrap().remove("data_seed");
        assert!(differing(&saved, &cfg).unwrap().is_empty());
        let other = TrainConfig {
            data_seed: Some(3),
            crop: (64, 128),
            ..cfg.clone()
        };
        assert_eq!(differing(&saved, &other).unwrap(), ["crop", "data_seed"]);
        // From before --losses: another objective.
        saved.as_object_mut().unwrap().remove("losses");
        assert_eq!(differing(&saved, &cfg).unwrap(), ["losses"]);
    }
}

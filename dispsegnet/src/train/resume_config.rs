//! The settings of a resumed run: `train --resume CHECKPOINT` alone
//! continues the checkpoint's run, in its folder, with its settings; a flag
//! given on the command line replaces the checkpoint's value (and, where it
//! shapes learning, the resume warns of it).

use std::path::Path;

use anyhow::Result;
use layers::checkpoint::Checkpoint;
use serde_json::Value;

use super::checkpoints::{saved_config, CONFIG_KEY};
use super::config::TrainConfig;

/// Each setting (its place in the configuration's JSON) with the `train`
/// flag that sets it (clap's id: the flag without `--`, `_` for `-`).
/// `losses` is set by four flags and handled on its own; a setting that
/// two flags set (the seeds) has a line for each.
pub const FLAGS: [(&str, &str); 36] = [
    ("preset", "preset"),
    ("data", "data"),
    ("synth_count", "synth_count"),
    ("synth_size", "synth_size"),
    ("synth_dir", "synth_dir"),
    ("crop", "crop"),
    ("steps", "steps"),
    ("lr", "lr"),
    ("lr_halve_every", "lr_halve_every"),
    ("seed", "seed"),
    ("seed", "init_seed"),
    ("data_seed", "seed"),
    ("data_seed", "data_seed"),
    ("maxdisp", "maxdisp"),
    ("out", "out"),
    ("checkpoint_every", "checkpoint_every"),
    ("keep_checkpoints", "keep_checkpoints"),
    ("validate_every", "validate_every"),
    ("val_pairs", "val_pairs"),
    ("weights.init", "w_init"),
    ("weights.refined", "w_ref"),
    ("weights.segmentation", "w_seg"),
    ("weights.init_photometric", "w_init_photometric"),
    ("weights.init_consistency", "w_init_consistency"),
    ("weights.init_regularisation", "w_init_regularisation"),
    ("weights.ref_photometric", "w_ref_photometric"),
    ("weights.ref_consistency", "w_ref_consistency"),
    ("weights.ref_smoothness", "w_ref_smoothness"),
    ("init", "init"),
    ("skip_nonfinite", "skip_nonfinite"),
    ("workers", "workers"),
    ("resources_every", "log_resources"),
    ("parallel.replicas", "replicas"),
    ("parallel.sync_bn", "sync_bn"),
    ("device", "device"),
    // Set by `--losses` and the shorthands `--no-smoothness`,
    // `--no-segmentation`, `--no-refine`.
    ("losses", "losses"),
];

/// The value at a dotted `path` of a JSON object.
fn at<'a>(v: &'a mut Value, path: &str) -> Option<&'a mut Value> {
    path.split('.').try_fold(v, |v, k| v.get_mut(k))
}

/// The configuration of a run resumed from `checkpoint`: the checkpoint's
/// own, with each setting whose flag was `given` on the command line taken
/// from `flags` (the configuration the command line makes), and the output
/// folder the checkpoint lies in (`<out>/checkpoints/step-N.safetensors`)
/// unless `--out` was given. The shorthands `--no-smoothness`,
/// `--no-segmentation` and `--no-refine` drop their terms from the
/// checkpoint's when `--losses` is not given. A checkpoint whose settings
/// are missing or unreadable leaves the flags as they are (the resume then
/// says that it could not compare them).
pub fn resumed_config(
    checkpoint: &Path,
    flags: &TrainConfig,
    given: &dyn Fn(&str) -> bool,
) -> Result<TrainConfig> {
    let ckpt = Checkpoint::read(checkpoint)?;
    let saved = ckpt
        .metadata()
        .get(CONFIG_KEY)
        .and_then(|s| saved_config(s).ok())
        .map(|(cfg, _)| cfg);
    let mut cfg = match saved {
        None => flags.clone(),
        Some(saved) => {
            let mut merged = serde_json::to_value(&saved)?;
            let mut now = serde_json::to_value(flags)?;
            for (path, flag) in FLAGS {
                if given(flag) {
                    let value = at(&mut now, path).map(|v| v.take());
                    if let (Some(slot), Some(value)) = (at(&mut merged, path), value) {
                        *slot = value;
                    }
                }
            }
            let mut cfg: TrainConfig = serde_json::from_value(merged)?;
            if !given("losses") {
                cfg.losses = saved.losses.clone().without(
                    given("no_smoothness"),
                    given("no_segmentation"),
                    given("no_refine"),
                );
            }
            cfg
        }
    };
    if !given("out") {
        let folder = checkpoint.parent().filter(|d| d.ends_with("checkpoints"));
        if let Some(run) = folder.and_then(Path::parent) {
            cfg.out = run.to_path_buf();
        }
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dotted paths of every leaf of a JSON object.
    fn leaves(v: &Value, prefix: &str, out: &mut Vec<String>) {
        match v.as_object() {
            Some(m) if !m.is_empty() && prefix != "data" => {
                for (k, v) in m {
                    let p = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    leaves(v, &p, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }

    #[test]
    fn every_setting_has_its_flag() {
        // A setting added without a flag here would be taken from the
        // checkpoint even when its flag is given.
        let mut all = Vec::new();
        leaves(
            &serde_json::to_value(TrainConfig::default()).unwrap(),
            "",
            &mut all,
        );
        let mut mapped: Vec<&str> = FLAGS.iter().map(|(p, _)| *p).collect();
        mapped.dedup();
        for p in &all {
            assert!(
                mapped.contains(&p.as_str()),
                "setting {p} has no flag in FLAGS"
            );
        }
        assert_eq!(all.len(), mapped.len(), "{all:?}");
    }
}

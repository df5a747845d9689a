//! The settings of a resumed run: `train --resume CHECKPOINT` alone
//! continues the checkpoint's run, in its folder, with its settings; a flag
//! given on the command line replaces the checkpoint's value (and, where it
//! shapes learning, the resume warns of it).

use std::path::Path;

use anyhow::Result;
use serde_json::Value;

use super::checkpoints::read_saved_run;
use super::config::TrainConfig;

/// Each setting (its place in the configuration's JSON) with the `train`
/// flag that sets it (clap's id: the flag without `--`, `_` for `-`).
/// `losses` is set by four flags and handled on its own; a setting that
/// two flags set (the seeds) has a line for each. `--data` names the data;
/// where it names a folder of pairs as the checkpoint's data is, it
/// replaces the folder only, and the pairs options keep their values but
/// for the flags given.
pub const FLAGS: [(&str, &str); 42] = [
    ("preset", "preset"),
    ("data", "data"),
    ("data.Pairs.scale", "scale"),
    ("data.Pairs.disp_scale", "disp_scale"),
    ("data.Pairs.val", "val"),
    ("data.Pairs.crop_scales", "crop_scales"),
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
    ("refine_image", "refine_image"),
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
    ("occlusion_mask", "occlusion_mask"),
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

/// The settings recorded in `checkpoint`: None where they are missing or
/// cannot be read (the resume then says that it could not compare them).
pub fn saved_settings(checkpoint: &Path) -> Result<Option<TrainConfig>> {
    Ok(read_saved_run(checkpoint).ok().flatten().map(|r| r.config))
}

/// `cfg` as JSON with its scene seed written out (`data_seed` is None
/// where it is the seed): a flag that sets one seed leaves the other.
fn with_both_seeds(cfg: &TrainConfig) -> Result<Value> {
    Ok(serde_json::to_value(TrainConfig {
        data_seed: Some(cfg.scene_seed()),
        ..cfg.clone()
    })?)
}

/// Whether both configurations (as JSON) read a folder of pairs.
fn both_pairs(a: &Value, b: &Value) -> bool {
    [a, b].iter().all(|v| v["data"].get("Pairs").is_some())
}

/// The configuration of a run resumed from `checkpoint`: its recorded
/// settings `saved` (see [`saved_settings`]), with each setting whose
/// flag was `given` on the command line taken from `flags` (the
/// configuration the command line makes, its pairs options applied to the
/// data the resume reads), and the output folder the checkpoint lies in
/// (`<out>/checkpoints/step-N.safetensors`) unless `--out` was given. The
/// shorthands `--no-smoothness`, `--no-segmentation` and `--no-refine`
/// drop their terms from the checkpoint's when `--losses` is not given.
/// Without `saved` the flags are taken as they are.
pub fn resumed_config(
    checkpoint: &Path,
    saved: Option<&TrainConfig>,
    flags: &TrainConfig,
    given: &dyn Fn(&str) -> bool,
) -> Result<TrainConfig> {
    let mut cfg = match saved {
        None => flags.clone(),
        Some(saved) => {
            let mut merged = with_both_seeds(saved)?;
            let mut now = with_both_seeds(flags)?;
            let pairs_folder_only = both_pairs(&merged, &now);
            for (path, flag) in FLAGS {
                if given(flag) {
                    let path = match path {
                        "data" if pairs_folder_only => "data.Pairs.dir",
                        _ => path,
                    };
                    let value = at(&mut now, path).cloned();
                    if let (Some(slot), Some(value)) = (at(&mut merged, path), value) {
                        *slot = value;
                    }
                }
            }
            let mut cfg: TrainConfig = serde_json::from_value(merged)?;
            cfg.data_seed = cfg.data_seed.filter(|&d| d != cfg.seed);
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
            Some(m) if !m.is_empty() => {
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
        // (A run on pairs, whose data has options of its own; `--data`
        // sets their folder.)
        let pairs = TrainConfig {
            data: super::super::DataSource::Pairs(crate::data::PairsSource::new("p")),
            ..TrainConfig::default()
        };
        let mut all = Vec::new();
        leaves(&serde_json::to_value(pairs).unwrap(), "", &mut all);
        let mut mapped: Vec<&str> = FLAGS.iter().map(|(p, _)| *p).collect();
        mapped.dedup();
        for p in &all {
            let path = if p == "data.Pairs.dir" { "data" } else { p };
            assert!(mapped.contains(&path), "setting {p} has no flag in FLAGS");
        }
        assert_eq!(all.len(), mapped.len(), "{all:?}");
    }
}

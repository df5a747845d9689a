//! The folder of a run's data: the generated set, made once under
//! `--synth-dir` and reused, or the folder the user gave.
//!
//! A generated set's folder is named by the generator version and the
//! settings that made it (`synthetic-g2-128x256-n200-seed0`), so a build
//! of another generator makes its own beside it and never rewrites a set
//! a process of another build may be reading. A set is generated in a
//! folder of its own and renamed into place whole, its `COMPLETE` marker
//! (which records the version and settings) written last: processes that
//! find no set at once each generate one, the first rename wins and the
//! others use it. A set whose marker disagrees with its name is refused.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::data::synth::{write_dataset, SynthConfig, GENERATOR_VERSION};

use super::config::{DataSource, TrainConfig};

/// The file that marks a generated set as written to the end.
pub const MARKER: &str = "COMPLETE";

/// What the marker of a generated set records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Marker {
    generator: u32,
    height: usize,
    width: usize,
    count: usize,
    seed: u64,
}

impl Marker {
    fn of(cfg: &TrainConfig) -> Marker {
        Marker {
            generator: GENERATOR_VERSION,
            height: cfg.synth_size.0,
            width: cfg.synth_size.1,
            count: cfg.synth_count,
            seed: cfg.scene_seed(),
        }
    }
}

/// The folder of a run's data: the generated set (made here if it is not
/// there yet, or was made by another generator), or the folder given.
pub fn data_root(cfg: &TrainConfig, quiet: bool) -> Result<PathBuf> {
    Ok(match &cfg.data {
        DataSource::Synthetic => synthetic_folder(cfg, quiet)?,
        DataSource::Cityscapes(p) if !p.join("leftImg8bit").is_dir() => bail!(
            "--data cityscapes:{}: not a Cityscapes root (no leftImg8bit folder)",
            p.display()
        ),
        DataSource::Kitti(p) | DataSource::Cityscapes(p) => p.clone(),
        DataSource::Pairs(p) => p.dir.clone(),
    })
}

/// The folder a generated set of `cfg`'s settings and this build's
/// generator lives in.
pub fn synthetic_dir(cfg: &TrainConfig) -> PathBuf {
    let (h, w) = cfg.synth_size;
    cfg.synth_dir.join(format!(
        "synthetic-g{GENERATOR_VERSION}-{h}x{w}-n{}-seed{}",
        cfg.synth_count,
        cfg.scene_seed()
    ))
}

/// Why the set in `dir` cannot be reused for `want`, if it cannot; `None`
/// when its marker matches.
fn stale(marker: &Path, want: &Marker) -> Option<String> {
    let text = std::fs::read_to_string(marker).unwrap_or_default();
    match serde_json::from_str::<Marker>(&text) {
        Ok(m) if m == *want => None,
        Ok(m) if m.generator != want.generator => Some(format!(
            "made by generator version {}, this build's is {}",
            m.generator, want.generator
        )),
        Ok(m) => Some(format!(
            "made with other settings ({}x{}, {} pairs, seed {}) than the folder's name says",
            m.height, m.width, m.count, m.seed
        )),
        Err(_) => Some(format!(
            "its {MARKER} marker does not record the generator (a build older than generator version {})",
            want.generator
        )),
    }
}

/// Numbers the folders this process generates sets in.
static NEXT_GENERATION: AtomicU64 = AtomicU64::new(0);

/// Generate the synthetic set once; later runs with the same settings and
/// generator reuse it.
fn synthetic_folder(cfg: &TrainConfig, quiet: bool) -> Result<PathBuf> {
    let dir = synthetic_dir(cfg);
    let training = dir.join("training");
    let marker = dir.join(MARKER);
    let want = Marker::of(cfg);
    let made = || marker.exists() && stale(&marker, &want).is_none();
    if marker.exists() {
        return match stale(&marker, &want) {
            None => Ok(training),
            Some(why) => bail!(
                "{}: {why}; delete the folder to generate it again",
                dir.display()
            ),
        };
    }
    let name = dir.file_name().expect("a set's folder has a name");
    let n = NEXT_GENERATION.fetch_add(1, Ordering::Relaxed);
    let scratch = cfg.synth_dir.join(format!(
        ".{}.tmp-{}-{n}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let generated = generate(cfg, &scratch, &want, quiet);
    let placed = generated.and_then(|()| {
        std::fs::rename(&scratch, &dir).with_context(|| {
            format!(
                "{}: cannot move the generated set into place from {}",
                dir.display(),
                scratch.display()
            )
        })
    });
    if placed.is_err() {
        let _ = std::fs::remove_dir_all(&scratch);
        // Another process put its set there first: that one is used.
        if !made() {
            placed?;
        }
    }
    Ok(training)
}

/// Write the set of `cfg` into `dir`, its marker `want` last.
fn generate(cfg: &TrainConfig, dir: &Path, want: &Marker, quiet: bool) -> Result<()> {
    let (h, w) = cfg.synth_size;
    let synth = SynthConfig::new(h, w);
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cfg.synth_count as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "generating synthetic pairs {bar:30} {pos}/{len} [{elapsed}<{eta}]",
        )
        .expect("valid template"),
    );
    write_dataset(dir, &synth, cfg.synth_count, cfg.scene_seed(), &|| {
        bar.inc(1)
    })?;
    bar.finish_and_clear();
    layers::write_atomic(&dir.join(MARKER), serde_json::to_string(want)?.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_marker_of_another_generator_or_other_settings_is_stale() {
        let dir = std::env::temp_dir().join(format!("dsn-marker-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(MARKER);
        let want = Marker::of(&TrainConfig::default());
        let stale_for = |m: &str| {
            std::fs::write(&path, m).unwrap();
            stale(&path, &want)
        };
        assert_eq!(stale_for(&serde_json::to_string(&want).unwrap()), None);
        let older = Marker {
            generator: GENERATOR_VERSION - 1,
            ..want.clone()
        };
        let why = stale_for(&serde_json::to_string(&older).unwrap()).unwrap();
        assert!(
            why.contains(&format!(
                "generator version {}, this build's is {GENERATOR_VERSION}",
                GENERATOR_VERSION - 1
            )),
            "{why}"
        );
        let other = Marker {
            count: want.count + 1,
            ..want.clone()
        };
        let why = stale_for(&serde_json::to_string(&other).unwrap()).unwrap();
        assert!(why.contains("other settings"), "{why}");
        let why = stale_for("").unwrap();
        assert!(why.contains("does not record the generator"), "{why}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

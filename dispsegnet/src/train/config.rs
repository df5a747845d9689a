//! Everything a training run is configured by, and how it turns into the
//! model configuration and the loss weights.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use tensor::{Device, View};

use crate::data::PairsSource;
use crate::loss::{
    segmentation_name, term_name, Loss, LossSet, LossWeights, OccludedPhotometric, TableTerm, Term,
};
use crate::model::{ModelConfig, Preset};
use crate::Error;

use super::replicas::ParallelConfig;

/// Where training pairs come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum DataSource {
    /// Generated street scenes (made once, then reused).
    Synthetic,
    /// A folder in KITTI 2015 layout (its `training/` folder or the folder
    /// holding `image_2`).
    Kitti(PathBuf),
    /// A Cityscapes root (with `leftImg8bit/`, `rightImg8bit/`, `gtFine/`).
    Cityscapes(PathBuf),
    /// A folder of one's own pairs (`pairs:DIR`, see [`crate::data::pairs`]).
    Pairs(PairsSource),
}

impl FromStr for DataSource {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        let path = |p: &str, kind: &'static str| {
            if p.is_empty() {
                Err(Error::DataSourceWithoutFolder {
                    given: s.to_string(),
                    kind,
                })
            } else {
                Ok(PathBuf::from(p))
            }
        };
        match s.split_once(':') {
            None if s == "synthetic" => Ok(DataSource::Synthetic),
            Some(("kitti", p)) => path(p, "kitti").map(DataSource::Kitti),
            Some(("cityscapes", p)) => path(p, "cityscapes").map(DataSource::Cityscapes),
            Some(("pairs", p)) => path(p, "pairs").map(|p| DataSource::Pairs(PairsSource::new(p))),
            _ => Err(Error::UnknownDataSource(s.to_string())),
        }
    }
}

/// A setting (a flag and its value, as `train` takes them) that cannot
/// work, and why.
/// An [`Error::Setting`] for `train`'s flag and value (`--crop 0x64`),
/// spoken of as the setting of [`TrainConfig`] that it sets, the flag
/// after it: `crop 0x64 (train --crop 0x64)`. `train_with` reports the same
/// errors to a caller who never saw the flags.
fn setting(flag_and_value: impl Into<String>, problem: impl Into<String>) -> Error {
    let given = flag_and_value.into();
    let setting = match given.strip_prefix("--") {
        Some(rest) => {
            let (flag, value) = rest.split_once(' ').unwrap_or((rest, ""));
            let field = match flag {
                "replicas" => "parallel.replicas".to_string(),
                "w-init" => "weights.init".to_string(),
                "w-ref" => "weights.refined".to_string(),
                "w-seg" => "weights.segmentation".to_string(),
                w if w.starts_with("w-") => format!("weights.{}", w[2..].replace('-', "_")),
                f => f.replace('-', "_"),
            };
            let value = if value.is_empty() {
                String::new()
            } else {
                format!(" {value}")
            };
            format!("{field}{value} (train --{flag}{value})")
        }
        None => given,
    };
    Error::Setting {
        setting,
        problem: problem.into(),
    }
}

/// The weights of SPEC §4, each changeable: stage weights, then the weight
/// of each loss within its stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WeightConfig {
    /// Weight of the initial-disparity stage (`--w-init`); default 0.3.
    pub init: f64,
    /// Weight of the refined-disparity stage (`--w-ref`); default 0.7.
    pub refined: f64,
    /// Weight of L_seg (`--w-seg`); default 0.1.
    pub segmentation: f64,
    /// Photometric loss within the initial stage; default 0.8.
    pub init_photometric: f64,
    /// Left-right consistency within the initial stage; default 0.01.
    pub init_consistency: f64,
    /// Regularisation within the initial stage; default 0.001.
    pub init_regularisation: f64,
    /// Photometric loss within the refined stage; default 0.8.
    pub ref_photometric: f64,
    /// Left-right consistency within the refined stage; default 0.05.
    pub ref_consistency: f64,
    /// Smoothness within the refined stage; default 0.005.
    pub ref_smoothness: f64,
}

impl WeightConfig {
    /// The stage weight × loss weight of a table term (`seg`: its weight).
    pub fn of(&self, t: TableTerm) -> f64 {
        match t {
            TableTerm::InitPhotometric => self.init * self.init_photometric,
            TableTerm::InitConsistency => self.init * self.init_consistency,
            TableTerm::InitRegularisation => self.init * self.init_regularisation,
            TableTerm::RefPhotometric => self.refined * self.ref_photometric,
            TableTerm::RefConsistency => self.refined * self.ref_consistency,
            TableTerm::RefSmoothness => self.refined * self.ref_smoothness,
            TableTerm::Segmentation => self.segmentation,
        }
    }

    /// Each weight with the flag of `train` that sets it.
    pub fn flags(&self) -> [(&'static str, f64); 9] {
        [
            ("w-init", self.init),
            ("w-ref", self.refined),
            ("w-seg", self.segmentation),
            ("w-init-photometric", self.init_photometric),
            ("w-init-consistency", self.init_consistency),
            ("w-init-regularisation", self.init_regularisation),
            ("w-ref-photometric", self.ref_photometric),
            ("w-ref-consistency", self.ref_consistency),
            ("w-ref-smoothness", self.ref_smoothness),
        ]
    }
}

impl Default for WeightConfig {
    fn default() -> Self {
        WeightConfig {
            init: 0.3,
            refined: 0.7,
            segmentation: 0.1,
            init_photometric: 0.8,
            init_consistency: 0.01,
            init_regularisation: 0.001,
            ref_photometric: 0.8,
            ref_consistency: 0.05,
            ref_smoothness: 0.005,
        }
    }
}

/// A training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The network's size; default [`Preset::Tiny`].
    #[serde(with = "preset_name")]
    pub preset: Preset,
    /// Where training pairs come from; default [`DataSource::Synthetic`].
    pub data: DataSource,
    /// Synthetic data: how many pairs; default 200 (a fifth of them the
    /// validation split).
    pub synth_count: usize,
    /// Synthetic data: the size (H, W) of each pair; default (128, 256).
    pub synth_size: (usize, usize),
    /// Synthetic data: the folder they are generated into (once, then
    /// reused); default `runs/data`.
    pub synth_dir: PathBuf,
    /// Random crop (H, W) of each training pair; default (128, 256).
    pub crop: (usize, usize),
    /// Optimiser steps; default 1600.
    pub steps: u64,
    /// Adam's learning rate; default 1e-3.
    pub lr: f64,
    /// Halve the learning rate every this many steps (0: never); default
    /// 800.
    pub lr_halve_every: u64,
    /// The initialisation's seed: the initial weights, and the order and
    /// crops of the training samples; the scenes' too unless `data_seed`.
    /// Default 0.
    pub seed: u64,
    /// The seed of the generated scene set; None (the default): `seed`
    /// (one seed moves both, as before the two were separate).
    #[serde(default)]
    pub data_seed: Option<u64>,
    /// The run's folder (log, curves, checkpoints, samples, summary);
    /// default `runs/train`.
    pub out: PathBuf,
    /// A checkpoint every this many steps; default 50.
    pub checkpoint_every: u64,
    /// Checkpoints kept (the oldest are deleted); default 3.
    pub keep_checkpoints: usize,
    /// A validation every this many steps; default 100.
    pub validate_every: u64,
    /// Validation pairs used during training (the final validation uses
    /// all); default 8.
    pub val_pairs: usize,
    /// The loss weights of SPEC §4; default [`WeightConfig::default`] (the
    /// paper's).
    pub weights: WeightConfig,
    /// The loss terms trained on, as the paper's table names them; without
    /// a `ref.*` term the network has no refinement stage. Default: all.
    pub losses: LossSet,
    /// The photometric terms of `losses` (init.p, ref.p) occlusion-aware
    /// (`--occlusion-mask`, beyond the SPEC): trained as the terms
    /// `<stage>.occluded_photometric.<view>` at the photometric weights
    /// (see [`crate::loss::OccludedPhotometric`]).
    #[serde(default)]
    pub occlusion_mask: bool,
    /// Start from this checkpoint's weights with a fresh optimiser (a
    /// fine-tune); recorded, not compared on resume. Default None.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// On a non-finite loss or gradient: skip the batch (else stop).
    /// Default false.
    pub skip_nonfinite: bool,
    /// Background loader threads; default 1.
    pub workers: usize,
    /// Log resident memory and open file descriptors every this many steps
    /// (0, the default: never).
    #[serde(default)]
    pub resources_every: u64,
    /// Data parallelism (absent from older checkpoints: one replica);
    /// default one replica.
    #[serde(default)]
    pub parallel: ParallelConfig,
    /// Where the network trains; a run may resume on another device.
    /// Default the CPU.
    #[serde(default, with = "device_name")]
    pub device: Device,
    /// The largest disparity instead of the preset's (an option beyond the
    /// SPEC, for scenes nearer than the preset's range); it changes no
    /// parameter's shape. Default None.
    #[serde(default)]
    pub maxdisp: Option<usize>,
    /// The refinement sees the view's image as well (an option beyond the
    /// SPEC, [`ModelConfig::refine_image`]): it adds 3 input channels to
    /// `refine.inp`. Default false.
    #[serde(default)]
    pub refine_image: bool,
}

impl Default for TrainConfig {
    /// The embedded default: the tiny preset on generated scenes, sized to
    /// finish within 15 minutes on 2 CPU cores, building and generating the
    /// data included. 1600 steps at 1e-3, halved at step 800 (chosen on
    /// the previous data generator, where D1-all on the 40 validation pairs
    /// fell from 17.7 % at step 600 to 6.4 % at 800 with the rate still at
    /// 1e-3; the old default, 600 steps halved every 200, ended at 15.1 %).
    /// README.md gives today's figures.
    fn default() -> Self {
        TrainConfig {
            preset: Preset::Tiny,
            data: DataSource::Synthetic,
            synth_count: 200,
            synth_size: (128, 256),
            synth_dir: PathBuf::from("runs/data"),
            crop: (128, 256),
            steps: 1600,
            lr: 1e-3,
            lr_halve_every: 800,
            seed: 0,
            data_seed: None,
            out: PathBuf::from("runs/train"),
            checkpoint_every: 50,
            keep_checkpoints: 3,
            validate_every: 100,
            val_pairs: 8,
            weights: WeightConfig::default(),
            losses: LossSet::all(),
            occlusion_mask: false,
            init: None,
            skip_nonfinite: false,
            workers: 1,
            resources_every: 0,
            parallel: ParallelConfig::default(),
            device: Device::Cpu,
            maxdisp: None,
            refine_image: false,
        }
    }
}

impl TrainConfig {
    /// The seed of the generated scenes: `data_seed`, else `seed`.
    pub fn scene_seed(&self) -> u64 {
        self.data_seed.unwrap_or(self.seed)
    }

    /// The configuration with every path absolute (relative ones taken
    /// from the working folder): what a run records, so that its resume
    /// from another working folder reads and writes the same folders.
    pub fn absolute(&self) -> Result<TrainConfig, Error> {
        let abs = |p: &Path| {
            absolute(p).map_err(|e| {
                setting(
                    p.display().to_string(),
                    format!("cannot be made an absolute path: {e}"),
                )
            })
        };
        let data = match &self.data {
            DataSource::Synthetic => DataSource::Synthetic,
            DataSource::Kitti(p) => DataSource::Kitti(abs(p)?),
            DataSource::Cityscapes(p) => DataSource::Cityscapes(abs(p)?),
            DataSource::Pairs(p) => DataSource::Pairs(PairsSource {
                dir: abs(&p.dir)?,
                ..p.clone()
            }),
        };
        Ok(TrainConfig {
            data,
            synth_dir: abs(&self.synth_dir)?,
            out: abs(&self.out)?,
            init: self.init.as_deref().map(abs).transpose()?,
            ..self.clone()
        })
    }

    /// The network this run trains: the preset's, without the refinement
    /// stage when no `ref.*` term is trained, at `maxdisp` if given, its
    /// refinement seeing the image under `refine_image`.
    pub fn model_config(&self) -> ModelConfig {
        let mut m = ModelConfig::preset(self.preset);
        m.refine = self.losses.has_refinement();
        m.refine_image = self.refine_image;
        if let Some(d) = self.maxdisp {
            m.maxdisp = d;
        }
        m
    }

    /// The weights of the built-in terms of SPEC §4 the run trains (stage
    /// weight × loss weight, each part over both views): those of
    /// `losses`, but for the photometric ones under `occlusion_mask`.
    pub fn loss_weights(&self) -> LossWeights {
        let mut out = LossWeights::empty();
        for t in self.losses.iter() {
            if self.occlusion_mask && matches!(t.stage_term(), Some((_, Term::Photometric))) {
                continue;
            }
            let w = self.weights.of(t);
            for view in [View::Left, View::Right] {
                let name = match t.stage_term() {
                    Some((stage, term)) => term_name(stage, term, view),
                    None => segmentation_name(view),
                };
                out.set(&name, w);
            }
        }
        out
    }

    /// The loss the run trains on: the built-in terms of
    /// [`TrainConfig::loss_weights`], and under `occlusion_mask` the
    /// occlusion-aware terms that stand for the photometric ones.
    pub fn loss(&self) -> Result<Loss, Error> {
        let builtin = Loss::builtin(&self.loss_weights())?;
        if !self.occlusion_mask {
            return Ok(builtin);
        }
        builtin.extended(&OccludedPhotometric::standing_for(
            &self.losses,
            &self.weights,
        )?)
    }

    /// Settings that cannot work: an [`Error::Setting`] naming the
    /// setting, its value and the flag of `train` that sets it
    /// (`crop 0x64 (train --crop 0x64): both sides must be positive`).
    pub fn validate(&self) -> Result<(), Error> {
        if let Some(d) = self.maxdisp {
            if d == 0 || !d.is_multiple_of(crate::model::SIZE_MULTIPLE) {
                return Err(setting(
                    format!("--maxdisp {d}"),
                    format!(
                        "must be a positive multiple of {}",
                        crate::model::SIZE_MULTIPLE
                    ),
                ));
            }
        }
        let (ch, cw) = self.crop;
        let crop = format!("--crop {ch}x{cw}");
        if ch == 0 || cw == 0 {
            return Err(setting(crop, "both sides must be positive"));
        }
        if let Some(why) = self.model_config().training_size_problem(ch, cw) {
            return Err(setting(crop, format!("too small to train on: {why}")));
        }
        if let Some((flag, w)) = self
            .weights
            .flags()
            .into_iter()
            .find(|(_, w)| !(w.is_finite() && *w >= 0.0))
        {
            return Err(setting(
                format!("--{flag} {w}"),
                "a loss weight must be a number >= 0",
            ));
        }
        if self.steps == 0 {
            return Err(setting("--steps 0", "nothing to train"));
        }
        if self.losses.is_empty() {
            return Err(setting(
                "--losses",
                format!(
                    "no loss term left to train on (give at least one of {})",
                    TableTerm::names().join(", ")
                ),
            ));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(setting(
                format!("--lr {}", self.lr),
                "must be a positive number",
            ));
        }
        for (flag, every) in [
            ("--checkpoint-every", self.checkpoint_every),
            ("--validate-every", self.validate_every),
        ] {
            if every == 0 {
                return Err(setting(format!("{flag} 0"), "must be at least 1"));
            }
        }
        if self.parallel.replicas == 0 {
            return Err(setting("--replicas 0", "at least 1 replica"));
        }
        if self.parallel.replicas > 1 && self.device != Device::Cpu {
            return Err(setting(
                format!("--replicas {}", self.parallel.replicas),
                format!(
                    "replicas run on CPU threads, not with device {} (several GPUs are the `train` program's --devices)",
                    self.device
                ),
            ));
        }
        if self.keep_checkpoints == 0 {
            return Err(setting("--keep-checkpoints 0", "must be at least 1"));
        }
        if self.data == DataSource::Synthetic {
            let (h, w) = self.synth_size;
            if h < ch || w < cw {
                return Err(setting(
                    crop,
                    format!("larger than the synthetic images ({h}x{w}, synth_size)"),
                ));
            }
            if self.synth_count < 5 {
                return Err(setting(
                    format!("--synth-count {}", self.synth_count),
                    "at least 5 pairs (one fifth is the validation split)",
                ));
            }
        }
        Ok(())
    }
}

/// `p` absolute, its longest existing part resolved (`..`, symbolic
/// links), so that one folder named from two working folders is one path.
fn absolute(p: &Path) -> std::io::Result<PathBuf> {
    let whole = std::path::absolute(p)?;
    for part in whole.ancestors() {
        if let (Ok(real), Ok(rest)) = (part.canonicalize(), whole.strip_prefix(part)) {
            // `join("")` would add a trailing `/`: a file's path would
            // then name a folder ("Not a directory").
            return Ok(if rest.as_os_str().is_empty() {
                real
            } else {
                real.join(rest)
            });
        }
    }
    Ok(whole)
}

/// A device in JSON as its name (`"cpu"`, `"cuda:0"`).
mod device_name {
    use serde::{Deserialize, Deserializer, Serializer};
    use tensor::Device;

    pub fn serialize<S: Serializer>(d: &Device, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&d.to_string())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Device, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

/// A preset in JSON as its name (`"tiny"`, `"paper"`).
mod preset_name {
    use super::Preset;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(p: &Preset, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(p.name())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Preset, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

/// A value that is not a size `HxW`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SizeError {
    /// No `x` between the height and the width.
    #[error("'{0}' is not a size HxW (height x width in pixels, e.g. 128x256)")]
    NotHxW(String),
    /// The height or the width is empty.
    #[error("'{value}' is not a size HxW (height x width in pixels, e.g. 128x256): the {side} is missing")]
    Missing {
        /// The value given.
        value: String,
        /// `height` or `width`.
        side: &'static str,
    },
    /// The height or the width is not a whole number.
    #[error("'{value}' is not a size HxW (height x width in pixels, e.g. 128x256): the {side} '{text}' is not a whole number")]
    NotANumber {
        /// The value given.
        value: String,
        /// `height` or `width`.
        side: &'static str,
        /// That side's text.
        text: String,
    },
}

/// Parses a size `HxW`, height then width in pixels: `128x256`, `64X128`,
/// spaces around either number allowed (`128 x 256`). Every program's size
/// flag reads it; 0 parses, and whoever uses the size says what is too
/// small.
pub fn parse_size(s: &str) -> Result<(usize, usize), SizeError> {
    let (h, w) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| SizeError::NotHxW(s.to_string()))?;
    let num = |text: &str, side| {
        let text = text.trim();
        if text.is_empty() {
            return Err(SizeError::Missing {
                value: s.to_string(),
                side,
            });
        }
        text.parse::<usize>().map_err(|_| SizeError::NotANumber {
            value: s.to_string(),
            side,
            text: text.to_string(),
        })
    };
    Ok((num(h, "height")?, num(w, "width")?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_existing_file_made_absolute_is_the_file() {
        let dir = std::env::temp_dir().join(format!("dispsegnet-absolute-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("step-0000002.safetensors");
        std::fs::write(&file, b"").unwrap();
        let abs = absolute(&file).unwrap();
        assert!(abs.is_file(), "{} is no file", abs.display());
        assert_eq!(abs, file.canonicalize().unwrap());
        let missing = dir.join("later/run");
        assert_eq!(
            absolute(&missing).unwrap(),
            dir.canonicalize().unwrap().join("later/run")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn data_sources_parse() {
        let parse = |s: &str| s.parse::<DataSource>();
        assert_eq!(parse("synthetic").unwrap(), DataSource::Synthetic);
        assert_eq!(parse("kitti:/d").unwrap(), DataSource::Kitti("/d".into()));
        assert_eq!(
            parse("cityscapes:c").unwrap(),
            DataSource::Cityscapes("c".into())
        );
        assert_eq!(
            parse("pairs:my pairs").unwrap(),
            DataSource::Pairs(PairsSource::new("my pairs"))
        );
        assert!(parse("kitti:").is_err());
        assert!(parse("pairs:").is_err());
        assert!(parse("imagenet:/x")
            .unwrap_err()
            .to_string()
            .contains("imagenet"));
    }

    #[test]
    fn sizes_parse() {
        // As train, eval, ablation and bench-model read them.
        assert_eq!(parse_size("128x256"), Ok((128, 256)));
        assert_eq!(parse_size("0x64"), Ok((0, 64)));
        // As synth read them: either case of x, spaces around the numbers.
        assert_eq!(parse_size("256x512"), Ok((256, 512)));
        assert_eq!(parse_size("64X128"), Ok((64, 128)));
        assert_eq!(parse_size(" 32 x 64 "), Ok((32, 64)));
        assert_eq!(parse_size("4x4"), Ok((4, 4)));
    }

    #[test]
    fn bad_sizes_name_the_value_and_the_form() {
        let message = |s: &str| parse_size(s).unwrap_err().to_string();
        assert_eq!(parse_size("128"), Err(SizeError::NotHxW("128".into())));
        assert_eq!(
            message("128"),
            "'128' is not a size HxW (height x width in pixels, e.g. 128x256)"
        );
        assert_eq!(
            message("ax4"),
            "'ax4' is not a size HxW (height x width in pixels, e.g. 128x256): \
             the height 'a' is not a whole number"
        );
        assert_eq!(
            message("64x"),
            "'64x' is not a size HxW (height x width in pixels, e.g. 128x256): \
             the width is missing"
        );
        for (bad, side) in [("x256", "height"), (" x 8", "height"), ("x", "height")] {
            assert_eq!(
                parse_size(bad),
                Err(SizeError::Missing {
                    value: bad.into(),
                    side
                }),
                "{bad}"
            );
        }
        for (bad, side, text) in [
            ("64x-1", "width", "-1"),
            ("1.5x8", "height", "1.5"),
            ("8x8x8", "width", "8x8"),
            ("a b x 8", "height", "a b"),
        ] {
            assert_eq!(
                parse_size(bad),
                Err(SizeError::NotANumber {
                    value: bad.into(),
                    side,
                    text: text.into()
                }),
                "{bad}"
            );
            assert!(message(bad).contains(&format!("'{bad}'")), "{bad}");
        }
        assert!(message("").contains("not a size HxW"));
    }

    #[test]
    fn settings_that_cannot_work_name_the_setting_its_value_and_flag() {
        let problem = |cfg: TrainConfig| match cfg.validate() {
            Err(Error::Setting { setting, problem }) => format!("{setting}: {problem}"),
            other => panic!("{other:?}"),
        };
        let d = TrainConfig::default;
        assert_eq!(
            problem(TrainConfig {
                checkpoint_every: 0,
                ..d()
            }),
            "checkpoint_every 0 (train --checkpoint-every 0): must be at least 1"
        );
        assert_eq!(
            problem(TrainConfig {
                validate_every: 0,
                ..d()
            }),
            "validate_every 0 (train --validate-every 0): must be at least 1"
        );
        assert_eq!(
            problem(TrainConfig {
                crop: (0, 64),
                ..d()
            }),
            "crop 0x64 (train --crop 0x64): both sides must be positive"
        );
        assert_eq!(
            problem(TrainConfig {
                weights: WeightConfig {
                    ref_smoothness: -1.0,
                    ..Default::default()
                },
                ..d()
            }),
            "weights.ref_smoothness -1 (train --w-ref-smoothness -1): a loss weight must be a number >= 0"
        );
        assert!(d().validate().is_ok());
    }

    #[test]
    fn default_weights_are_the_papers() {
        assert_eq!(TrainConfig::default().loss_weights(), LossWeights::paper());
    }

    #[test]
    fn ablations_drop_their_terms() {
        let cfg = TrainConfig {
            losses: LossSet::all().without(true, true, false),
            ..Default::default()
        };
        let w = cfg.loss_weights();
        assert!(w
            .iter()
            .all(|(n, _)| !n.contains("smoothness") && !n.starts_with("segmentation")));
        assert_eq!(w.iter().count(), 10);
        assert!(cfg.model_config().refine);
    }

    #[test]
    fn a_set_without_ref_terms_has_no_refinement_stage() {
        let cfg = TrainConfig {
            losses: "init.p,init.c,init.r,seg".parse().unwrap(),
            ..Default::default()
        };
        assert!(!cfg.model_config().refine);
        let names: Vec<String> = cfg
            .loss_weights()
            .iter()
            .map(|(n, _)| n.to_string())
            .collect();
        assert!(names.iter().all(|n| !n.starts_with("ref.")), "{names:?}");
        assert_eq!(names.len(), 8);
        let empty = TrainConfig {
            losses: LossSet::of(&[]),
            ..Default::default()
        };
        assert!(empty
            .validate()
            .unwrap_err()
            .to_string()
            .contains("--losses"));
    }

    #[test]
    fn the_occlusion_mask_keeps_the_stages_and_the_terms_of_its_set() {
        let masked = |losses: &str| TrainConfig {
            losses: losses.parse().unwrap(),
            occlusion_mask: true,
            ..Default::default()
        };
        let names = |cfg: &TrainConfig| -> Vec<String> {
            cfg.loss().unwrap().names().map(String::from).collect()
        };
        // ref.p is the refined stage's only term: the stage stays, and its
        // masked terms read the refined D.
        let cfg = masked("init.p,init.c,ref.p");
        assert!(cfg.model_config().refine);
        assert_eq!(
            names(&cfg),
            [
                "init.consistency.left",
                "init.consistency.right",
                "init.occluded_photometric.left",
                "init.occluded_photometric.right",
                "ref.occluded_photometric.left",
                "ref.occluded_photometric.right"
            ]
        );
        // The photometric terms alone: their four masked terms train.
        let cfg = masked("init.p,ref.p");
        assert!(cfg.validate().is_ok());
        assert_eq!(names(&cfg).len(), 4);
        assert_eq!(
            cfg.loss()
                .unwrap()
                .weights()
                .get("init.occluded_photometric.left"),
            Some(0.3 * 0.8)
        );
        // Without the mask the plain terms train.
        let plain = TrainConfig {
            occlusion_mask: false,
            ..cfg
        };
        assert_eq!(names(&plain)[0], "init.photometric.left");
    }
}

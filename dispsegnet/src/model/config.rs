//! The sizes of the network (SPEC §6): presets `paper` and `tiny`, and the
//! switches a training program may turn.

use std::fmt;
use std::str::FromStr;

use crate::Error;

/// The two presets of SPEC §6.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// The paper's network: ResNet-50 trunk, 30.4 M trainable values.
    Paper,
    /// A small network with the same structure, 0.3 M values.
    Tiny,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Tiny => "tiny",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = Error;
    fn from_str(s: &str) -> Result<Preset, Error> {
        match s {
            "paper" => Ok(Preset::Paper),
            "tiny" => Ok(Preset::Tiny),
            other => Err(Error::UnknownPreset(other.to_string())),
        }
    }
}

/// Every size of the network. Build one from a preset and change fields to
/// experiment; `validate` says what does not fit.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelConfig {
    /// Trunk width: stem channels; bottleneck mids are width·1, 2, 4, 8.
    pub width: usize,
    /// Bottlenecks in layer1..layer4.
    pub blocks: [usize; 4],
    /// Stereo features F (3-D widths are F, 2F, 4F).
    pub features: usize,
    /// Embedding channels E.
    pub embed: usize,
    /// Channels of the PSP mix layer.
    pub psp: usize,
    /// Largest disparity (a multiple of 64); the cost volume has maxdisp/4 levels.
    pub maxdisp: usize,
    /// Channels of the refinement network.
    pub refine_channels: usize,
    /// Segmentation classes.
    pub classes: usize,
    /// Run the refinement stage; when false (an ablation) the refined
    /// disparity is the initial one and `refine.*` holds no parameters.
    pub refine: bool,
    /// The refinement also sees the view's image (an option beyond the
    /// SPEC, for sharper depth edges, as StereoNet's refinement): its
    /// input is concat(D_init / maxdisp, embedding, image), so
    /// `refine.inp.conv.weight` has 1 + E + 3 input channels, not 1 + E.
    /// Default false (the SPEC's network).
    pub refine_image: bool,
}

/// Inputs are padded to multiples of this (the trunk's and cost
/// network's total stride).
pub const SIZE_MULTIPLE: usize = 64;
/// Slope of every leaky ReLU.
pub const LEAKY_SLOPE: f64 = 0.2;

impl ModelConfig {
    pub fn preset(p: Preset) -> ModelConfig {
        match p {
            Preset::Paper => ModelConfig {
                width: 64,
                blocks: [3, 4, 6, 3],
                features: 32,
                embed: 32,
                psp: 512,
                maxdisp: 192,
                refine_channels: 32,
                classes: 19,
                refine: true,
                refine_image: false,
            },
            Preset::Tiny => ModelConfig {
                width: 8,
                blocks: [1, 1, 1, 1],
                features: 8,
                embed: 8,
                psp: 16,
                maxdisp: 64,
                refine_channels: 8,
                classes: 19,
                refine: true,
                refine_image: false,
            },
        }
    }

    pub fn paper() -> ModelConfig {
        ModelConfig::preset(Preset::Paper)
    }

    pub fn tiny() -> ModelConfig {
        ModelConfig::preset(Preset::Tiny)
    }

    /// Channels of the trunk's layer4 output (the PSP input): 4·8·width.
    pub fn trunk_channels(&self) -> usize {
        32 * self.width
    }

    /// Channels of layer1's output (the stereo head's input): 4·width.
    pub fn layer1_channels(&self) -> usize {
        4 * self.width
    }

    /// Cost-volume levels, maxdisp/4.
    pub fn levels(&self) -> usize {
        self.maxdisp / 4
    }

    /// Why an `h × w` crop cannot be trained on, if it cannot. The losses
    /// need three pixels a side (3×3 SSIM windows, second differences), and
    /// batch norm in training needs two values per channel at the cost
    /// network's coarsest level, which runs one view at a time on 1/64 of
    /// the crop padded to multiples of 64 and on the levels halved 4 times.
    pub fn training_size_problem(&self, h: usize, w: usize) -> Option<String> {
        if h < 3 || w < 3 {
            return Some("the losses need at least 3 pixels a side".into());
        }
        let depth = (0..4).fold(self.levels(), |d, _| d.div_ceil(2));
        let (hp, wp) = (h.div_ceil(SIZE_MULTIPLE), w.div_ceil(SIZE_MULTIPLE));
        let values = depth * hp * wp;
        (values < 2).then(|| {
            format!(
                "padded to {}x{}, it leaves {values} value per channel at the cost network's \
                 coarsest level, where batch norm needs two; make a side longer than {SIZE_MULTIPLE} \
                 (e.g. 64x128)",
                hp * SIZE_MULTIPLE,
                wp * SIZE_MULTIPLE
            )
        })
    }

    /// Is every size usable? The error ([`Error::ModelConfig`]) names the
    /// field that is not.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = [
            ("width", self.width),
            ("features", self.features),
            ("embed", self.embed),
            ("psp", self.psp),
            ("maxdisp", self.maxdisp),
            ("refine_channels", self.refine_channels),
            ("classes", self.classes),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(Error::ModelConfig(format!("{name} must be positive")));
        }
        if let Some(i) = self.blocks.iter().position(|&b| b == 0) {
            return Err(Error::ModelConfig(format!(
                "layer{} needs at least one block",
                i + 1
            )));
        }
        if !self.maxdisp.is_multiple_of(SIZE_MULTIPLE) {
            return Err(Error::ModelConfig(format!(
                "maxdisp {} is not a multiple of {SIZE_MULTIPLE}",
                self.maxdisp
            )));
        }
        Ok(())
    }
}

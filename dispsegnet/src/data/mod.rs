//! Data: KITTI 2015 and Cityscapes readers, a folder of one's own pairs
//! ([`pairs`]: PNG or JPEG, optional PFM or PNG ground truth), a synthetic stereo street-scene
//! generator with exact ground truth, and a background crop loader.
//!
//! Every reader yields [`StereoSample`]s of plain types (no tensors): images
//! CHW with 3 channels scaled to [−1, 1], disparity maps H·W in pixels
//! (0 = no ground truth, KITTI's convention), labels H·W as the 19 Cityscapes
//! train ids (255 = ignore).
//!
//! Train/validation split ([`Split`]): the last `round(n / 5)` pairs of a
//! folder, sorted by file name, are the validation set, the rest the training
//! set. For KITTI 2015's 200 training pairs that is the paper's split, the last
//! 40. Cityscapes has its own `train`/`val`/`test` folders and does not use it.

pub mod cityscapes;
pub mod image_file;
pub mod kitti;
pub mod labels;
pub mod pairs;
pub mod pfm;
pub mod pipeline;
pub mod png_io;
pub mod synth;

use std::path::{Path, PathBuf};

pub use cityscapes::CityscapesDataset;
pub use kitti::{Calib, KittiDataset};
pub use pairs::{PairsDataset, PairsSource};
pub use pipeline::{crop_sample, Loader, LoaderConfig};
pub use synth::{SynthConfig, SynthDataset};

/// Everything that can go wrong reading a data set. Every variant names the
/// file or folder concerned and what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: missing folder ({what})")]
    MissingDir { path: PathBuf, what: String },
    #[error("{path}: missing file ({what})")]
    MissingFile { path: PathBuf, what: String },
    #[error("{left}: left image has no matching right image {right}")]
    MissingPair { left: PathBuf, right: PathBuf },
    #[error("{path}: no images found")]
    Empty { path: PathBuf },
    // The I/O error is in the message, not a `source`, so that a chain
    // printed with `{:#}` does not say it twice.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path}: not a PNG file")]
    NotPng { path: PathBuf },
    #[error("{path}: unreadable PNG ({msg})")]
    Decode { path: PathBuf, msg: String },
    /// A file of another format than expected, or a damaged JPEG or PFM;
    /// `msg` says which.
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error("{path}: wrong PNG pixel format: expected {expected}, found {found}")]
    WrongDepth {
        path: PathBuf,
        expected: &'static str,
        found: String,
    },
    #[error(
        "{path}: size {found_w}x{found_h} (WxH) differs from {reference} of size {ref_w}x{ref_h}"
    )]
    SizeMismatch {
        path: PathBuf,
        found_w: usize,
        found_h: usize,
        reference: PathBuf,
        ref_w: usize,
        ref_h: usize,
    },
    #[error("{path}: label id {id} at (x {x}, y {y}) is out of range (Cityscapes ids are 0..=33, or 255)")]
    LabelOutOfRange {
        path: PathBuf,
        id: u8,
        x: usize,
        y: usize,
    },
    #[error("{path}: bad calibration file ({msg})")]
    BadCalib { path: PathBuf, msg: String },
    #[error("{path}: cannot write ({msg})")]
    Write { path: PathBuf, msg: String },
    #[error("sample index {index} out of range for a data set of {len}")]
    Index { index: usize, len: usize },
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.to_path_buf(),
            error: source,
        }
    }
}

/// One stereo pair with whatever ground truth the data set has.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoSample {
    pub height: usize,
    pub width: usize,
    /// Left image, CHW, 3 channels, scaled to [−1, 1] (`v / 127.5 − 1`).
    pub left: Vec<f32>,
    /// Right image, same layout.
    pub right: Vec<f32>,
    /// Left disparity over all pixels with ground truth (`disp_occ_0`),
    /// H·W, in pixels, 0 = no ground truth.
    pub disp_occ: Option<Vec<f32>>,
    /// Left disparity on pixels visible in both views (`disp_noc_0`).
    pub disp_noc: Option<Vec<f32>>,
    /// Left labels as train ids 0..=18, 255 = ignore, H·W.
    pub labels: Option<Vec<u8>>,
    /// File stem of the left image (e.g. `000123_10`).
    pub name: String,
}

impl StereoSample {
    /// Whether any disparity ground truth is present.
    pub fn has_disparity(&self) -> bool {
        self.disp_occ.is_some() || self.disp_noc.is_some()
    }
}

/// Which part of a folder of pairs to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Every pair.
    All,
    /// All but the last `round(n / 5)` pairs (KITTI 2015: the first 160).
    Train,
    /// The last `round(n / 5)` pairs (KITTI 2015: the last 40).
    Val,
}

impl Split {
    const ALL: [Split; 3] = [Split::All, Split::Train, Split::Val];

    /// The name `--split` takes.
    pub fn name(self) -> &'static str {
        match self {
            Split::All => "all",
            Split::Train => "train",
            Split::Val => "val",
        }
    }

    /// The index range of this split among `n` sorted pairs.
    pub fn range(self, n: usize) -> std::ops::Range<usize> {
        let n_val = ((n as f64) * 0.2).round() as usize;
        let n_val = n_val.min(n);
        match self {
            Split::All => 0..n,
            Split::Train => 0..n - n_val,
            Split::Val => n - n_val..n,
        }
    }
}

impl std::str::FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Split::ALL
            .into_iter()
            .find(|sp| sp.name() == s)
            .ok_or_else(|| format!("unknown split '{s}' (expected all, train or val)"))
    }
}

/// A source of stereo samples.
pub trait Dataset: Send + Sync {
    /// Number of samples.
    fn len(&self) -> usize;
    /// Whether there are no samples.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Reads (or generates) sample `i`.
    fn get(&self, i: usize) -> Result<StereoSample, DataError>;
    /// Whether samples carry disparity ground truth. Without it, evaluation
    /// reports that there is no ground truth; training is unsupervised anyway.
    fn has_disparity(&self) -> bool;
    /// Whether samples carry semantic labels (without them L_seg = 0).
    fn has_labels(&self) -> bool;
    /// Name of sample `i` without reading it.
    fn name(&self, i: usize) -> String;
    /// Camera calibration, where the data set has one.
    fn calib(&self) -> Option<Calib> {
        None
    }
    /// Where the pairs come from, for a reader of the figures: the folder
    /// and which of its pairs (e.g. "KITTI layout in d/training: pairs
    /// 161-200 of 200 (split val)").
    fn source(&self) -> String {
        format!("{} pairs", self.len())
    }
}

/// Opens a folder as a data set, guessing its layout: a Cityscapes root (with
/// `leftImg8bit/`) reads its `train` or `val` folder for those splits and
/// both for `all`; anything else is read as KITTI.
pub fn open_dataset(root: &Path, split: Split) -> Result<Box<dyn Dataset>, DataError> {
    if root.join("leftImg8bit").is_dir() {
        let folders: &[&str] = match split {
            Split::All => &["train", "val"],
            Split::Train => &["train"],
            Split::Val => &["val"],
        };
        Ok(Box::new(CityscapesDataset::open_folders(root, folders)?))
    } else {
        Ok(Box::new(KittiDataset::open(root, split)?))
    }
}

/// Converts interleaved 8-bit RGB (HWC) to CHW floats in [−1, 1].
pub fn rgb8_to_chw(rgb: &[u8], height: usize, width: usize) -> Vec<f32> {
    let n = height * width;
    let mut out = vec![0.0f32; 3 * n];
    for (i, px) in rgb.chunks_exact(3).enumerate().take(n) {
        for c in 0..3 {
            out[c * n + i] = px[c] as f32 / 127.5 - 1.0;
        }
    }
    out
}

/// Converts CHW floats in [−1, 1] back to interleaved 8-bit RGB.
pub fn chw_to_rgb8(chw: &[f32], height: usize, width: usize) -> Vec<u8> {
    let n = height * width;
    let mut out = vec![0u8; 3 * n];
    for i in 0..n {
        for c in 0..3 {
            let v = (chw[c * n + i] + 1.0) * 127.5;
            out[3 * i + c] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

#[cfg(test)]
mod tests;

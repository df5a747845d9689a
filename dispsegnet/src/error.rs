//! The one error type of the library's fallible calls. Every message names
//! what it is about: the file, the flag and its value, the field, the
//! parameter or output.

use std::path::PathBuf;

use autograd::{BackwardError, GradgradcheckError};
use tensor::DType;

use crate::data::DataError;
use crate::loss::TableTerm;

/// Why a call of the library failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A data set cannot be read (the data module's own error).
    #[error(transparent)]
    Data(#[from] DataError),

    /// A model configuration that cannot be built; the message names the
    /// field.
    #[error("model config: {0}")]
    ModelConfig(String),
    /// A preset name that is neither `paper` nor `tiny`.
    #[error("unknown preset '{0}' (expected 'paper' or 'tiny')")]
    UnknownPreset(String),

    /// A training setting that cannot work: `setting` is the setting of
    /// `TrainConfig` with its value and the flag of `train` that sets it
    /// (`crop 0x64 (train --crop 0x64)`), or a flag of a program with its value;
    /// `problem` says why.
    #[error("{setting}: {problem}")]
    Setting {
        /// The setting and its value.
        setting: String,
        /// Why it cannot work.
        problem: String,
    },
    /// A data source that is none of `synthetic`, `kitti:PATH`,
    /// `cityscapes:PATH`, `pairs:PATH`.
    #[error(
        "unknown data source '{0}' (expected synthetic, kitti:PATH, cityscapes:PATH or pairs:PATH)"
    )]
    UnknownDataSource(String),
    /// `kitti:`, `cityscapes:` or `pairs:` without a folder; `given` is the whole
    /// argument.
    #[error("'{given}': give the folder after '{kind}:'")]
    DataSourceWithoutFolder {
        /// The whole argument.
        given: String,
        /// `kitti`, `cityscapes` or `pairs`.
        kind: &'static str,
    },
    /// A name that is no term of the paper's table.
    #[error("unknown loss term '{0}' (the terms: {names})", names = TableTerm::names().join(", "))]
    UnknownLossTerm(String),
    /// A term that cannot join a loss (`dispsegnet::loss::Loss`): `name`
    /// is the term's name, `problem` says why.
    #[error("loss term '{name}': {problem}")]
    LossTerm {
        /// The term's name.
        name: String,
        /// Why it cannot join.
        problem: String,
    },

    /// `--sync-bn` on a step where some replicas' pairs have labels and
    /// others do not.
    #[error("--sync-bn: {with} of the {world} pairs of this step have segmentation labels; synchronised batch norm needs all or none of them to")]
    SyncBnLabels {
        /// Pairs with labels.
        with: usize,
        /// Pairs of the step.
        world: usize,
    },
    /// A backward pass failed (autograd's error).
    #[error(transparent)]
    Backward(#[from] BackwardError),

    /// Gradient audit: a parameter, output or input (`0`, named) is not
    /// in float64.
    #[error("gradient audit: {0} is {1}; the audit needs float64")]
    AuditNotFloat64(String, DType),
    /// Gradient audit of a second derivative: the gradient could not be
    /// built as a graph (an op without a graph-building rule, named), or
    /// its two rules disagree.
    #[error("gradient audit, second order: {0}")]
    AuditSecondOrder(GradgradcheckError),
    /// Gradient audit: no parameter (or output) of this name.
    #[error("gradient audit: no parameter or output named '{0}'")]
    AuditUnknownName(String),
    /// No network output of this name (`dispsegnet::model::OUTPUT_NAMES`).
    #[error("no network output named '{0}' (they are disp_init, disp, logits, embedding and embedding_lo, each .left or .right)")]
    UnknownOutput(String),
    /// Gradient audit: no parameter or term given.
    #[error("gradient audit: nothing to check (no names given)")]
    AuditEmpty,
    /// An output file cannot be made from its inputs (sizes, values,
    /// camera); nothing was written.
    #[error("{}: not written: {msg}", path.display())]
    NotWritten {
        /// The file.
        path: PathBuf,
        /// Why.
        msg: String,
    },
    /// The file system refused a write; the message names the file (and,
    /// from `layers::write_atomic`, the stage that failed).
    #[error("{0}")]
    Write(std::io::Error),
}

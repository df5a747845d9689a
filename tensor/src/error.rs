//! The one error type of `tensor`: what can fail for a reason outside the
//! program (user data that does not fit a shape, a device that cannot be
//! opened, a kernel source NVRTC rejects). Misuse inside the program (shapes
//! that do not fit an op, operands on two devices) panics instead, naming
//! the op and the shapes.

use crate::dtype::DType;

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// A constructor's values do not fill the shape it was given.
    #[error("{values} values do not fill shape {shape:?} ({elements} elements)")]
    ShapeMismatch {
        values: usize,
        shape: Vec<usize>,
        elements: usize,
    },
    /// A device name that is not `cpu`, `cuda` or `cuda:N`.
    #[error("unknown device '{0}': expected 'cpu', 'cuda' or 'cuda:N'")]
    UnknownDevice(String),
    /// A CUDA device asked of a build without the `cuda` feature.
    #[error(
        "CUDA device requested but this build has no CUDA support: rebuild with `--features cuda`"
    )]
    NoCudaSupport,
    /// A CUDA device asked where no driver (or NVRTC) can be loaded.
    #[error("CUDA device requested but no usable CUDA driver was found")]
    NoDriver,
    /// An ordinal beyond the GPUs the driver reports.
    #[error("cuda:{ordinal} requested but the driver reports {count} GPU(s)")]
    NoSuchDevice { ordinal: usize, count: usize },
    /// The driver failed while opening or querying a device.
    #[error("cuda:{ordinal}: {detail}")]
    Driver { ordinal: usize, detail: String },
    /// The NVRTC library cannot be loaded.
    #[error("NVRTC (libnvrtc) not found")]
    NvrtcMissing,
    /// NVRTC rejected a kernel source: its log.
    #[error("NVRTC: kernel source `{source_name}` ({dtype}):\n{log}")]
    Compile {
        source_name: &'static str,
        dtype: DType,
        log: String,
    },
}

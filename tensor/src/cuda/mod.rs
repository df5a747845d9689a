//! The CUDA backend, behind the cargo feature `cuda`.
//!
//! - `device.rs`: one context and one stream per GPU, opened on first use;
//!   kernels compiled once per process by NVRTC, per element type; cuBLAS.
//! - `storage.rs`: device buffers (stream-ordered allocation from the
//!   driver's memory pool, which keeps freed memory for reuse).
//! - `launch.rs`: a small builder that launches a kernel with raw arguments.
//! - one file per op family beside them, each with its CUDA C source in
//!   `kernels/`.
//!
//! Work is queued on the device's stream; only copies to the host wait.

pub(crate) mod batch_norm;
pub(crate) mod conv;
pub(crate) mod cost_volume;
mod device;
pub(crate) mod elementwise;
mod launch;
pub(crate) mod matmul;
mod operands;
pub(crate) mod optim;
pub(crate) mod pool;
pub(crate) mod reduce;
pub(crate) mod resize;
pub(crate) mod shape;
pub(crate) mod soft_argmin;
pub(crate) mod softmax;
mod storage;
pub(crate) mod warp;

pub use conv::{
    allow_tf32, conv_deterministic, cudnn_available, force_conv_fallback, set_allow_tf32,
    set_conv_deterministic, set_cudnn_log,
};
pub use device::{available, device_count, CudaDevice};
pub(crate) use launch::{grid_1d, KernelSource, Launch};
pub(crate) use operands::on_gpu;
pub use storage::{CudaBuf, CudaStorage};

/// Every kernel source of the backend (register new ones here), so that
/// `check_kernel_sources` can compile them all without a GPU.
const SOURCES: &[&KernelSource] = &[
    &elementwise::SOURCE,
    &conv::SOURCE,
    &reduce::SOURCE,
    &shape::SOURCE,
    &softmax::SOURCE,
    &soft_argmin::SOURCE,
    &optim::SOURCE,
    &pool::SOURCE,
    &resize::SOURCE,
    &warp::SOURCE,
    &cost_volume::SOURCE,
    &batch_norm::SOURCE,
];

/// Why the kernel sources could not all be compiled.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KernelCheckError {
    /// The NVRTC library cannot be loaded: nothing could be checked.
    NvrtcMissing,
    /// A source failed to compile: NVRTC's log.
    Compile(String),
}

impl std::fmt::Display for KernelCheckError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KernelCheckError::NvrtcMissing => f.write_str("NVRTC (libnvrtc) not found"),
            KernelCheckError::Compile(log) => f.write_str(log),
        }
    }
}

impl std::error::Error for KernelCheckError {}

/// Compile every kernel source for both element types with NVRTC alone (no
/// driver or GPU needed) for the given virtual architecture, e.g.
/// `compute_90`. Returns the first compile log on failure.
pub fn check_kernel_sources(arch: &str) -> Result<usize, KernelCheckError> {
    // SAFETY: only probes whether the shared library can be opened.
    if !unsafe { cudarc::nvrtc::sys::is_culib_present() } {
        return Err(KernelCheckError::NvrtcMissing);
    }
    let mut n = 0;
    for src in SOURCES {
        for dtype in [crate::DType::F32, crate::DType::F64] {
            launch::compile(src, dtype, arch).map_err(KernelCheckError::Compile)?;
            n += 1;
        }
    }
    Ok(n)
}

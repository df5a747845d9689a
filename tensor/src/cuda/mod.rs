//! CUDA support, behind the cargo feature `cuda`: what every op's GPU
//! kernels (`ops/<family>/cuda.rs`) build on.
//!
//! - `device.rs`: one context and one stream per GPU, opened on first use;
//!   kernels compiled once per process by NVRTC, per element type; cuBLAS.
//! - `storage.rs`: device buffers (stream-ordered allocation from the
//!   driver's memory pool, which keeps freed memory for reuse).
//! - `launch.rs`: compiling a kernel source, and a small builder that
//!   launches a kernel with raw arguments.
//! - `cudnn.rs`: whether cuDNN loads, and handles on a device's stream.
//! - `settings.rs`: process-wide switches the application sets (TF32,
//!   deterministic convolutions, ...).
//!
//! Work is queued on the device's stream; only copies to the host wait.

pub(crate) mod cudnn;
mod device;
mod launch;
pub(crate) mod settings;
mod storage;

pub use cudnn::cudnn_available;
pub use device::{available, device_count, CudaDevice};
pub(crate) use launch::{compile, grid_1d, KernelSource, Launch};
pub use settings::{
    allow_tf32, conv_deterministic, force_conv_fallback, set_allow_tf32, set_conv_deterministic,
    set_cudnn_log,
};
pub use storage::{CudaBuf, CudaStorage};

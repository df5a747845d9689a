//! The cuDNN library: whether it loads, and handles on a device's stream.
//! Convolutions (`ops/conv/cuda/cudnn.rs`) are its one user; they keep a
//! handle per device with their cached problems.

use std::sync::OnceLock;

use cudarc::cudnn::{result, sys};

use super::CudaDevice;

/// Whether the cuDNN library can be loaded (probed once).
pub(crate) fn present() -> bool {
    static PRESENT: OnceLock<bool> = OnceLock::new();
    // SAFETY: only probes whether the shared library can be opened.
    *PRESENT.get_or_init(|| unsafe { sys::is_culib_present() })
}

/// Whether the cuDNN library was found (convolutions then use it unless
/// `force_conv_fallback(true)`).
pub fn cudnn_available() -> bool {
    present()
}

/// A status as a result, with cuDNN's name for a failure.
pub(crate) fn check(status: sys::cudnnStatus_t) -> Result<(), String> {
    status.result().map_err(|e| e.to_string())
}

/// A new handle whose work goes to `dev`'s stream, once the sub-libraries
/// that convolutions load are checked to match.
pub(crate) fn create_handle(dev: &CudaDevice) -> Result<sys::cudnnHandle_t, String> {
    dev.context().bind_to_thread().map_err(|e| e.to_string())?;
    // SAFETY: plain library queries; they load the sub-libraries that
    // convolutions need and say whether they match.
    unsafe {
        check(sys::cudnnOpsVersionCheck())?;
        check(sys::cudnnCnnVersionCheck())?;
    }
    let handle = result::create_handle().map_err(|e| e.to_string())?;
    // SAFETY: the handle is new; the stream is the device's, alive for the
    // process.
    unsafe { result::set_stream(handle, dev.stream().cu_stream() as sys::cudaStream_t) }
        .map_err(|e| e.to_string())?;
    Ok(handle)
}

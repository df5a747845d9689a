//! Process-wide CUDA settings, set by the application (the library reads
//! no environment variable): TF32 math, deterministic convolution
//! algorithms, the im2col path for every convolution, and logging of
//! cuDNN's algorithm searches. Each takes effect at the next op.

use std::sync::atomic::{AtomicBool, Ordering};

static TF32: AtomicBool = AtomicBool::new(false);
static DETERMINISTIC: AtomicBool = AtomicBool::new(false);
static FALLBACK: AtomicBool = AtomicBool::new(false);
static CUDNN_LOG: AtomicBool = AtomicBool::new(false);

/// Let f32 convolutions use TF32 tensor cores (cuDNN's default math, and
/// cuBLAS's TF32 compute type on the im2col path). Off by default.
/// Algorithms are chosen and cached per setting.
pub fn set_allow_tf32(allow: bool) {
    TF32.store(allow, Ordering::Relaxed);
}

/// Whether f32 convolutions may use TF32 (see `set_allow_tf32`).
pub fn allow_tf32() -> bool {
    TF32.load(Ordering::Relaxed)
}

/// Take only deterministic cuDNN algorithms, so that repeated convolutions
/// give the same bits (the im2col path and the bias kernels always do).
/// Off by default: cuDNN's fastest algorithm may sum with atomics, and the
/// fastest deterministic one can be many times slower (see
/// `ops/conv/cuda/cudnn.rs`).
pub fn set_conv_deterministic(on: bool) {
    DETERMINISTIC.store(on, Ordering::Relaxed);
}

/// Whether convolutions take deterministic algorithms only.
pub fn conv_deterministic() -> bool {
    DETERMINISTIC.load(Ordering::Relaxed)
}

/// Route every convolution through the im2col + cuBLAS path even where
/// cuDNN is present (for tests and comparisons).
pub fn force_conv_fallback(force: bool) {
    FALLBACK.store(force, Ordering::Relaxed);
}

pub(crate) fn conv_fallback_forced() -> bool {
    FALLBACK.load(Ordering::Relaxed)
}

/// Print each cuDNN algorithm search's outcome (algorithm, math,
/// workspace, time) on stderr. Off by default.
pub fn set_cudnn_log(on: bool) {
    CUDNN_LOG.store(on, Ordering::Relaxed);
}

pub(crate) fn cudnn_log() -> bool {
    CUDNN_LOG.load(Ordering::Relaxed)
}

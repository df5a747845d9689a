//! Tensor operations, a folder per family (see `README.md` beside this
//! file): `mod.rs` holds the public methods on `Tensor` with their shape
//! checks and the one dispatch (`dispatch::operands`), `cpu.rs` the host
//! kernels, `cuda.rs` and `<family>.cu` the GPU kernels.

pub mod batch_norm;
pub mod conv;
pub mod cost_volume;
pub(crate) mod dispatch;
pub mod elementwise;
pub mod matmul;
pub mod optim;
pub mod pool;
pub mod reduce;
pub mod resize;
pub mod shape;
pub mod soft_argmin;
pub mod softmax;
pub mod warp;

/// Every family's CUDA C source (register a new family's here), so that
/// `check_kernel_sources` compiles them all without a GPU.
#[cfg(feature = "cuda")]
const KERNEL_SOURCES: &[&crate::cuda::KernelSource] = &[
    &elementwise::cuda::SOURCE,
    &conv::cuda::SOURCE,
    &reduce::cuda::SOURCE,
    &shape::cuda::SOURCE,
    &softmax::cuda::SOURCE,
    &soft_argmin::cuda::SOURCE,
    &optim::cuda::SOURCE,
    &pool::cuda::SOURCE,
    &resize::cuda::SOURCE,
    &warp::cuda::SOURCE,
    &cost_volume::cuda::SOURCE,
    &batch_norm::cuda::SOURCE,
];

/// Compile every kernel source for both element types with NVRTC alone (no
/// driver or GPU needed) for the given virtual architecture, e.g.
/// `compute_90`; the number of sources × element types compiled, or the
/// first failure (NVRTC missing, or the compile log).
#[cfg(feature = "cuda")]
pub fn check_kernel_sources(arch: &str) -> Result<usize, crate::Error> {
    // SAFETY: only probes whether the shared library can be opened.
    if !unsafe { cudarc::nvrtc::sys::is_culib_present() } {
        return Err(crate::Error::NvrtcMissing);
    }
    let mut n = 0;
    for src in KERNEL_SOURCES {
        for dtype in [crate::DType::F32, crate::DType::F64] {
            crate::cuda::compile(src, dtype, arch)?;
            n += 1;
        }
    }
    Ok(n)
}

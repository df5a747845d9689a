//! Every CUDA kernel source compiles with NVRTC, for both element types.
//! Needs only libnvrtc (no GPU): it runs wherever NVRTC is on the loader's
//! path. Without it the test says why it skipped, and fails where
//! `DISPSEGNET_REQUIRE_CUDA=1` asks for CUDA; a compile error always fails.
#![cfg(feature = "cuda")]

mod common;

use tensor::cuda::KernelCheckError;

#[test]
fn every_kernel_source_compiles() {
    match tensor::cuda::check_kernel_sources("compute_90") {
        Ok(n) => eprintln!("compiled {n} kernel modules"),
        Err(KernelCheckError::NvrtcMissing) => common::skip_or_fail("NVRTC (libnvrtc) not found"),
        Err(e) => panic!("{e}"),
    }
}

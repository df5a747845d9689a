//! Every CUDA kernel source compiles with NVRTC, for both element types.
//! Needs only libnvrtc (no GPU): it runs wherever NVRTC is on the loader's
//! path. Without it the test says why it skipped, and fails where
//! `DISPSEGNET_REQUIRE_CUDA=1` asks for CUDA; a compile error always fails.
#![cfg(feature = "cuda")]

mod common;

#[test]
fn every_kernel_source_compiles() {
    match tensor::ops::check_kernel_sources("compute_90") {
        Ok(n) => eprintln!("compiled {n} kernel modules"),
        Err(e @ tensor::Error::NvrtcMissing) => common::skip_or_fail(&e.to_string()),
        Err(e) => panic!("{e}"),
    }
}

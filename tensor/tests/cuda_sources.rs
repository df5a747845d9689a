//! Every CUDA kernel source compiles with NVRTC, for both element types.
//! Needs only libnvrtc (no GPU): it runs wherever NVRTC is on the loader's
//! path and says why it skipped elsewhere.
#![cfg(feature = "cuda")]

#[test]
fn every_kernel_source_compiles() {
    match tensor::cuda::check_kernel_sources("compute_90") {
        Ok(n) => eprintln!("compiled {n} kernel modules"),
        Err(e) if e.contains("not found") => eprintln!("skipped: {e}"),
        Err(e) => panic!("{e}"),
    }
}

//! The GPU of the CUDA tests.

use tensor::Device;

/// The GPU, or `None` with the reason printed, so the suite passes on
/// machines without CUDA; where `DISPSEGNET_REQUIRE_CUDA=1` asks for CUDA
/// (`scripts/cuda-run.sh`, `scripts/gpu-verify.sh`), a missing GPU fails
/// the test instead.
pub fn gpu() -> Option<Device> {
    let Err(why) = tensor::device::check_available(Device::Cuda(0)) else {
        return Some(Device::Cuda(0));
    };
    if std::env::var("DISPSEGNET_REQUIRE_CUDA").as_deref() == Ok("1") {
        panic!("DISPSEGNET_REQUIRE_CUDA=1, but {why}");
    }
    eprintln!("skipped: {why}");
    None
}

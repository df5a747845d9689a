//! Shared helpers of the CUDA-against-CPU tests.
#![allow(dead_code)]

use tensor::{DType, Device, Rng, Tensor};

/// The GPU to test on, or `None` where there is none, so the suite passes
/// on machines without CUDA (see [`skip_or_fail`]).
pub fn gpu() -> Option<Device> {
    match tensor::device::check_available(Device::Cuda(0)) {
        Ok(()) => Some(Device::Cuda(0)),
        Err(why) => {
            skip_or_fail(&why.to_string());
            None
        }
    }
}

/// A CUDA test that cannot run here: it says why (on stderr, shown with
/// `--nocapture`) and passes, unless `DISPSEGNET_REQUIRE_CUDA=1` asks for
/// CUDA (as `scripts/cuda-run.sh` does on the GPU machine): then it fails.
pub fn skip_or_fail(why: &str) {
    if std::env::var("DISPSEGNET_REQUIRE_CUDA").as_deref() == Ok("1") {
        panic!("DISPSEGNET_REQUIRE_CUDA=1, but {why}");
    }
    eprintln!("skipped: {why}");
}

/// Random values in [-1, 1) with a fixed seed.
pub fn rand(shape: &[usize], dtype: DType, seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, -1.0, 1.0, dtype, &mut Rng::new(seed))
}

/// Relative tolerance of a CUDA result against its CPU twin.
pub fn tolerance(dtype: DType) -> f64 {
    match dtype {
        DType::F32 => 1e-5,
        DType::F64 => 1e-12,
    }
}

/// Assert `gpu` (any device) equals `cpu` within `rtol` relative to the
/// largest magnitude of `cpu`, naming `what` on failure.
pub fn assert_close(what: &str, cpu: &Tensor, gpu: &Tensor, rtol: f64) {
    assert_close_scaled(what, cpu, gpu, rtol, 1e-30);
}

/// Each element within `rtol` of its own CPU value (plus `floor` times the
/// largest one, for values that are zero in exact arithmetic): where values
/// span orders of magnitude (softmax probabilities), a check relative to
/// the largest value alone would hardly look at the small ones.
pub fn assert_close_elementwise(what: &str, cpu: &Tensor, gpu: &Tensor, rtol: f64, floor: f64) {
    assert_eq!(cpu.shape(), gpu.shape(), "{what}: shapes differ");
    let (a, b) = (cpu.to_vec_f64(), gpu.to_vec_f64());
    let scale = largest_finite(&a);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            close_or_same_non_finite(*x, *y, rtol * x.abs() + floor * scale),
            "{what}: element {i}: cpu {x}, cuda {y} (rtol {rtol} of the element, floor {floor} of {scale})"
        );
    }
}

/// As `assert_close`, relative to at least `min_scale`: for results that
/// are zero in exact arithmetic, where both sides hold only rounding of
/// terms of that size. Non-finite values (a division by zero, say) must
/// be the same on both sides (both NaN, or the same infinity) and do not
/// count towards the scale, which is the largest finite magnitude.
pub fn assert_close_scaled(what: &str, cpu: &Tensor, gpu: &Tensor, rtol: f64, min_scale: f64) {
    assert_eq!(cpu.shape(), gpu.shape(), "{what}: shapes differ");
    assert_eq!(cpu.dtype(), gpu.dtype(), "{what}: dtypes differ");
    let (a, b) = (cpu.to_vec_f64(), gpu.to_vec_f64());
    let scale = largest_finite(&a).max(min_scale);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            close_or_same_non_finite(*x, *y, rtol * scale),
            "{what}: element {i}: cpu {x}, cuda {y} (rtol {rtol}, scale {scale})"
        );
    }
}

/// The largest magnitude among the finite values of `values` (0 if none).
pub fn largest_finite(values: &[f64]) -> f64 {
    values
        .iter()
        .filter(|x| x.is_finite())
        .fold(0f64, |m, x| m.max(x.abs()))
}

/// `x` and `y` within `tol` of each other where `x` is finite; otherwise
/// the same non-finite value (both NaN, or the same infinity).
pub fn close_or_same_non_finite(x: f64, y: f64, tol: f64) -> bool {
    if x.is_finite() {
        (x - y).abs() <= tol
    } else {
        (x.is_nan() && y.is_nan()) || x == y
    }
}

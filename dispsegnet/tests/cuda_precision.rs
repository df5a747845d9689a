//! `--precision` reaches the GPU's convolutions: with TF32 allowed an f32
//! convolution rounds its products to TF32 (errors near 1e-3 against
//! float64), with FP32 it is strict (near 1e-7), and `Precision::in_effect`
//! (what `bench-model` labels its figures with) says which. The switch is
//! process-wide, so this file holds one test: no other test runs in its
//! process while it flips it. Skips without a GPU.
#![cfg(feature = "cuda")]

use dispsegnet::settings::Precision;
use tensor::{ConvParams, DType, Device, Rng, Tensor};

/// ‖a − b‖ / ‖b‖.
fn rel_error(a: &Tensor, b: &Tensor) -> f64 {
    let (a, b) = (a.to_vec_f64(), b.to_vec_f64());
    let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
    let norm: f64 = b.iter().map(|y| y * y).sum();
    (diff / norm).sqrt()
}

#[test]
fn the_precision_flag_reaches_the_gpus_convolutions() {
    let dev = Device::Cuda(0);
    if let Err(why) = tensor::device::check_available(dev) {
        if std::env::var("DISPSEGNET_REQUIRE_CUDA").as_deref() == Ok("1") {
            panic!("DISPSEGNET_REQUIRE_CUDA=1, but {why}");
        }
        eprintln!("skipped: {why}");
        return;
    }
    let mut rng = Rng::new(3);
    // 64 input channels × 3×3: sums of 576 products.
    let x = Tensor::randn(&[1, 64, 32, 32], 0.0, 1.0, DType::F64, &mut rng);
    let w = Tensor::randn(&[64, 64, 3, 3], 0.0, 0.1, DType::F64, &mut rng);
    let p = ConvParams::new(&[1, 1], &[1, 1], &[1, 1]);
    let exact = x.conv(&w, None, &p);
    let on_gpu = || {
        let (x, w) = (
            x.to_dtype(DType::F32).to_device(dev),
            w.to_dtype(DType::F32).to_device(dev),
        );
        x.conv(&w, None, &p).to_device(Device::Cpu)
    };

    Precision::Tf32.apply();
    assert_eq!(Precision::in_effect(dev, DType::F32), "tf32");
    assert_eq!(Precision::in_effect(Device::Cpu, DType::F32), "fp32");
    assert_eq!(Precision::in_effect(dev, DType::F64), "fp64");
    let tf32 = rel_error(&on_gpu(), &exact);

    Precision::Fp32.apply();
    assert_eq!(Precision::in_effect(dev, DType::F32), "fp32");
    let fp32 = rel_error(&on_gpu(), &exact);
    eprintln!("convolution against float64: TF32 {tf32:.2e}, FP32 {fp32:.2e}");
    assert!(fp32 < 1e-5, "FP32: {fp32:.2e} from float64");
    assert!(
        tf32 > 1e-4 && tf32 > 20.0 * fp32,
        "TF32 {tf32:.2e} against FP32 {fp32:.2e}: --precision tf32 did not reach the convolution"
    );
}

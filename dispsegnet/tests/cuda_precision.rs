//! `--precision` reaches the GPU's convolutions: with TF32 allowed an f32
//! convolution rounds its products to TF32 (errors near 1e-3 against
//! float64) in each direction (forward, input and weight gradients) of a
//! 2-D and a 3-D convolution, with FP32 it is strict (near 1e-7), and
//! `Precision::in_effect` (what `bench-model` labels its figures with)
//! says which. The switch is
//! process-wide, so this file holds one test: no other test runs in its
//! process while it flips it. Skips without a GPU.
#![cfg(feature = "cuda")]

mod support;

use dispsegnet::settings::Precision;
use support::gpu::gpu;
use tensor::{ConvParams, DType, Device, Rng, Tensor};

/// ‖a − b‖ / ‖b‖.
fn rel_error(a: &Tensor, b: &Tensor) -> f64 {
    let (a, b) = (a.to_vec_f64(), b.to_vec_f64());
    let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
    let norm: f64 = b.iter().map(|y| y * y).sum();
    (diff / norm).sqrt()
}

/// One convolution problem: its input, weight and output gradient in
/// float64, and its parameters.
struct Problem {
    name: &'static str,
    x: Tensor,
    w: Tensor,
    gy: Tensor,
    p: ConvParams,
}

impl Problem {
    /// Sums of 1152 (2-D) and 1728 (3-D) products, large enough that
    /// tensor cores pay in every direction (TF32 takes the fastest
    /// algorithm but for near ties: at 64 channels and 32×32 an FMA kernel
    /// was twice as fast for the input gradient).
    fn all(rng: &mut Rng) -> Vec<Problem> {
        let mut make = |name, x: &[usize], w: &[usize], spatial: usize| {
            let x = Tensor::randn(x, 0.0, 1.0, DType::F64, rng);
            let w = Tensor::randn(w, 0.0, 0.1, DType::F64, rng);
            let p = ConvParams::new(&vec![1; spatial], &vec![1; spatial], &vec![1; spatial]);
            let y = x.conv(&w, None, &p);
            let gy = Tensor::randn(y.shape(), 0.0, 1.0, DType::F64, rng);
            Problem { name, x, w, gy, p }
        };
        vec![
            make("conv2d", &[2, 128, 64, 64], &[128, 128, 3, 3], 2),
            make("conv3d", &[1, 64, 16, 32, 32], &[64, 64, 3, 3, 3], 3),
        ]
    }

    /// The three directions (forward, input gradient, weight gradient) in
    /// float64, or in f32 on `dev`, each brought back to the CPU.
    fn directions(&self, dev: Option<Device>) -> [(&'static str, Tensor); 3] {
        let on = |t: &Tensor| match dev {
            Some(d) => t.to_dtype(DType::F32).to_device(d),
            None => t.clone(),
        };
        let (x, w, gy) = (on(&self.x), on(&self.w), on(&self.gy));
        let back = |t: Tensor| t.to_device(Device::Cpu);
        [
            ("forward", back(x.conv(&w, None, &self.p))),
            (
                "input gradient",
                back(gy.conv_input_grad(&w, x.shape(), &self.p)),
            ),
            (
                "weight gradient",
                back(x.conv_weight_grad(&gy, w.shape(), &self.p)),
            ),
        ]
    }
}

#[test]
fn the_precision_flag_reaches_the_gpus_convolutions() {
    let Some(dev) = gpu() else { return };
    // DISPSEGNET_CUDNN_LOG=1 prints each algorithm search.
    dispsegnet::settings::Settings::from_env().apply();
    let problems = Problem::all(&mut Rng::new(3));
    let errors = |precision: Precision| {
        precision.apply();
        problems
            .iter()
            .flat_map(|pb| {
                let exact = pb.directions(None);
                pb.directions(Some(dev))
                    .into_iter()
                    .zip(exact)
                    .map(|((dir, got), (_, want))| {
                        (format!("{} {dir}", pb.name), rel_error(&got, &want))
                    })
                    .collect::<Vec<_>>()
            })
            .collect::<Vec<_>>()
    };

    let tf32 = errors(Precision::Tf32);
    assert_eq!(Precision::in_effect(dev, DType::F32), "tf32");
    assert_eq!(Precision::in_effect(Device::Cpu, DType::F32), "fp32");
    assert_eq!(Precision::in_effect(dev, DType::F64), "fp64");
    let fp32 = errors(Precision::Fp32);
    assert_eq!(Precision::in_effect(dev, DType::F32), "fp32");
    let mut missed = Vec::new();
    for ((what, tf32), (_, fp32)) in tf32.iter().zip(&fp32) {
        eprintln!("{what} against float64: TF32 {tf32:.2e}, FP32 {fp32:.2e}");
        assert!(*fp32 < 1e-5, "{what}: FP32 {fp32:.2e} from float64");
        if !(*tf32 > 1e-4 && *tf32 > 20.0 * fp32) {
            missed.push(format!("{what} (TF32 {tf32:.2e} against FP32 {fp32:.2e})"));
        }
    }
    assert!(
        missed.is_empty(),
        "--precision tf32 did not reach these convolutions: {}",
        missed.join("; ")
    );
}

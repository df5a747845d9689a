//! Convolution benchmarks of issue 3's table (f32) on the GPU: forward and
//! forward + backward (input and weight gradients, as autograd computes
//! them, called on the tensors directly), through cuDNN in strict FP32,
//! then the forward with TF32 allowed, and both through the im2col +
//! cuBLAS path (which 1×1 convolutions always take). Every timed call
//! waits for the device (`CudaDevice::synchronize`), so the times are the
//! GPU's work plus launch overhead. Each case prints a `RESULT` line with
//! its median time and GFLOP/s. Needs `--features cuda` and a GPU; run one
//! case with a filter, e.g. `-- conv3d_64to32`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use tensor::cuda::CudaDevice;
use tensor::{ConvParams, DType, Device, Rng, Tensor};

#[path = "common/conv_cases.rs"]
mod conv_cases;

use conv_cases::{median, Case, Kind, CASES};

impl Case {
    fn params(&self) -> ConvParams {
        let s = self.input.len() - 2;
        ConvParams::new(
            &vec![self.stride; s],
            &vec![self.padding; s],
            &vec![self.dilation; s],
        )
    }

    fn forward(&self, x: &Tensor, w: &Tensor) -> Tensor {
        match self.kind {
            Kind::Conv2d | Kind::Conv3d => x.conv(w, None, &self.params()),
            // Output padding 1 doubles each axis, as the model's Deconv3d.
            Kind::ConvTranspose3d => x.conv_transpose(w, None, &self.params(), &[1; 3]),
        }
    }

    /// The input and weight gradients given the output gradient `gy`.
    fn backward(&self, x: &Tensor, w: &Tensor, gy: &Tensor) -> (Tensor, Tensor) {
        let p = self.params();
        match self.kind {
            Kind::Conv2d | Kind::Conv3d => (
                gy.conv_input_grad(w, x.shape(), &p),
                x.conv_weight_grad(gy, w.shape(), &p),
            ),
            Kind::ConvTranspose3d => (gy.conv(w, None, &p), gy.conv_weight_grad(x, w.shape(), &p)),
        }
    }
}

/// Benchmark `run` as `name` (each call followed by a device
/// synchronisation) and print its median time and throughput.
fn measure(c: &mut Criterion, dev: &Arc<CudaDevice>, name: &str, flops: f64, run: impl Fn()) {
    let mut group = c.benchmark_group("cuda_conv");
    group.throughput(Throughput::Elements(flops as u64));
    group.sampling_mode(SamplingMode::Flat);
    let mut per_iter = Vec::new();
    group.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                run();
                dev.synchronize();
            }
            let d = t.elapsed();
            per_iter.push(d.as_secs_f64() / iters as f64);
            d
        })
    });
    group.finish();
    if per_iter.is_empty() {
        return; // filtered out
    }
    let best = per_iter.iter().copied().fold(f64::INFINITY, f64::min);
    let s = median(per_iter);
    println!(
        "RESULT {name}: median {:.3} ms, {:.1} GFLOP/s (best {:.3} ms)",
        s * 1e3,
        flops / s / 1e9,
        best * 1e3,
    );
}

fn benches(c: &mut Criterion) {
    if !tensor::cuda::available() {
        eprintln!("skipped: no CUDA driver or GPU on this machine");
        return;
    }
    let dev = CudaDevice::get(0).expect("cuda:0");
    let gpu = Device::Cuda(0);
    println!(
        "cuDNN {}",
        if tensor::cuda::cudnn_available() {
            "found"
        } else {
            "not found: every case takes the im2col path"
        }
    );
    for case in CASES {
        let y_shape = case.output_shape();
        let flops = case.flops(&y_shape);
        let mut rng = Rng::new(0);
        let x = Tensor::randn(case.input, 0.0, 1.0, DType::F32, &mut rng).to_device(gpu);
        let w = Tensor::randn(case.weight, 0.0, 0.1, DType::F32, &mut rng).to_device(gpu);
        let gy = Tensor::randn(&y_shape, 0.0, 1.0, DType::F32, &mut rng).to_device(gpu);
        let fwd = || {
            std::hint::black_box(case.forward(&x, &w));
        };
        measure(c, &dev, &format!("{}/fwd", case.name), flops, fwd);
        let fwd_bwd = || {
            std::hint::black_box(case.forward(&x, &w));
            std::hint::black_box(case.backward(&x, &w, &gy));
        };
        measure(
            c,
            &dev,
            &format!("{}/fwd+bwd", case.name),
            3.0 * flops,
            fwd_bwd,
        );
        tensor::cuda::set_allow_tf32(true);
        measure(c, &dev, &format!("{}/fwd_tf32", case.name), flops, fwd);
        tensor::cuda::set_allow_tf32(false);
        tensor::cuda::force_conv_fallback(true);
        measure(c, &dev, &format!("{}/fwd_im2col", case.name), flops, fwd);
        measure(
            c,
            &dev,
            &format!("{}/fwd+bwd_im2col", case.name),
            3.0 * flops,
            fwd_bwd,
        );
        tensor::cuda::force_conv_fallback(false);
    }
}

criterion_group! {
    name = cuda_conv;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2))
        .without_plots();
    targets = benches
}
criterion_main!(cuda_conv);

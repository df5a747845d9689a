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

enum Kind {
    Conv2d,
    Conv3d,
    ConvTranspose3d,
}

struct Case {
    name: &'static str,
    kind: Kind,
    input: &'static [usize],
    weight: &'static [usize],
    stride: usize,
    padding: usize,
    dilation: usize,
}

/// The cases of `benches/conv.rs` (issue 3).
const CASES: &[Case] = &[
    Case {
        name: "conv2d_7x7_s2_p3",
        kind: Kind::Conv2d,
        input: &[2, 3, 256, 512],
        weight: &[64, 3, 7, 7],
        stride: 2,
        padding: 3,
        dilation: 1,
    },
    Case {
        name: "conv2d_3x3_p1",
        kind: Kind::Conv2d,
        input: &[2, 64, 64, 128],
        weight: &[64, 64, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
    },
    Case {
        name: "conv2d_1x1",
        kind: Kind::Conv2d,
        input: &[2, 256, 64, 128],
        weight: &[64, 256, 1, 1],
        stride: 1,
        padding: 0,
        dilation: 1,
    },
    Case {
        name: "conv2d_3x3_d2_p2",
        kind: Kind::Conv2d,
        input: &[2, 256, 32, 64],
        weight: &[256, 256, 3, 3],
        stride: 1,
        padding: 2,
        dilation: 2,
    },
    Case {
        name: "conv3d_64to32",
        kind: Kind::Conv3d,
        input: &[1, 64, 48, 64, 128],
        weight: &[32, 64, 3, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
    },
    Case {
        name: "conv3d_32to32",
        kind: Kind::Conv3d,
        input: &[1, 32, 48, 64, 128],
        weight: &[32, 32, 3, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
    },
    Case {
        name: "conv_transpose3d_s2",
        kind: Kind::ConvTranspose3d,
        input: &[1, 64, 24, 32, 64],
        weight: &[64, 32, 3, 3, 3],
        stride: 2,
        padding: 1,
        dilation: 1,
    },
];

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

    fn output_shape(&self) -> Vec<usize> {
        let (s, p, d) = (self.stride, self.padding, self.dilation);
        let mut shape = vec![self.input[0], self.weight[0]];
        for (&i, &k) in self.input[2..].iter().zip(&self.weight[2..]) {
            shape.push(match self.kind {
                Kind::Conv2d | Kind::Conv3d => (i + 2 * p - d * (k - 1) - 1) / s + 1,
                Kind::ConvTranspose3d => (i - 1) * s + d * (k - 1) + 2 - 2 * p,
            });
        }
        if let Kind::ConvTranspose3d = self.kind {
            shape[1] = self.weight[1];
        }
        shape
    }

    /// Floating-point operations of the forward pass: 2 per multiply-add.
    fn flops(&self, y_shape: &[usize]) -> f64 {
        let k: usize = self.weight[2..].iter().product();
        match self.kind {
            Kind::Conv2d | Kind::Conv3d => {
                2.0 * (y_shape.iter().product::<usize>() * self.weight[1] * k) as f64
            }
            Kind::ConvTranspose3d => {
                2.0 * (self.input.iter().product::<usize>() * self.weight[1] * k) as f64
            }
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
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

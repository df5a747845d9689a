//! Benchmarks of the non-convolution kernels, forward + backward, in f32:
//! the warp (3 channels, 1×3×256×512; PyTorch 8.1 ms), batch-norm in
//! training (2×64×128×256; PyTorch 14.1 ms) and the element-wise leaky ReLU
//! and abs with their backward (g·f'(x)) and a broadcasting subtraction on
//! 1×16×48×64×128, a 3-D map of the model.
//! Criterion prints the time per iteration and the throughput: pixels per
//! second for the warp, input bytes per second for the others.

use std::hint::black_box;
use std::time::Duration;

use autograd::{grad, Var};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use tensor::{DType, Rng, Tensor};

fn warp(c: &mut Criterion) {
    let (n, ch, h, w) = (1, 3, 256, 512);
    let mut rng = Rng::new(0);
    let img = Var::param(Tensor::rand_uniform(
        &[n, ch, h, w],
        -1.0,
        1.0,
        DType::F32,
        &mut rng,
    ));
    let disp = Var::param(Tensor::rand_uniform(
        &[n, 1, h, w],
        0.0,
        64.0,
        DType::F32,
        &mut rng,
    ));
    let gy = Tensor::ones(&[n, ch, h, w], DType::F32);
    let mut group = c.benchmark_group("warp");
    group.throughput(Throughput::Elements((n * h * w) as u64));
    group.bench_function("fwd+bwd 1x3x256x512 f32", |b| {
        b.iter(|| {
            let y = img.warp(&disp, -1.0);
            black_box(grad(&y, &gy, &[&img, &disp]))
        })
    });
    group.finish();
}

fn batch_norm(c: &mut Criterion) {
    let shape = [2, 64, 128, 256];
    let mut rng = Rng::new(1);
    let x = Var::param(Tensor::randn(&shape, 0.5, 2.0, DType::F32, &mut rng));
    let w = Var::param(Tensor::ones(&[64], DType::F32));
    let b = Var::param(Tensor::zeros(&[64], DType::F32));
    let (rm, rv) = (
        Tensor::zeros(&[64], DType::F32),
        Tensor::ones(&[64], DType::F32),
    );
    let gy = Tensor::randn(&shape, 0.0, 1.0, DType::F32, &mut rng);
    let mut group = c.benchmark_group("batch_norm");
    group.throughput(Throughput::Bytes((x.value().numel() * 4) as u64));
    group.bench_function("train fwd+bwd 2x64x128x256 f32", |bench| {
        bench.iter(|| {
            let (y, running) = x.batch_norm(&w, &b, &rm, &rv, true, 0.1, 1e-5);
            black_box(running);
            black_box(grad(&y, &gy, &[&x, &w, &b]))
        })
    });
    group.finish();
}

fn elementwise(c: &mut Criterion) {
    let shape = [1, 16, 48, 64, 128];
    let mut rng = Rng::new(2);
    let x = Tensor::randn(&shape, 0.0, 1.0, DType::F32, &mut rng);
    let g = Tensor::randn(&shape, 0.0, 1.0, DType::F32, &mut rng);
    let mut group = c.benchmark_group("elementwise");
    group.throughput(Throughput::Bytes((x.numel() * 4) as u64));
    group.bench_function("leaky_relu 1x16x48x64x128 f32", |b| {
        b.iter(|| black_box(x.leaky_relu(0.2)))
    });
    group.bench_function("leaky_relu backward 1x16x48x64x128 f32", |b| {
        b.iter(|| black_box(g.mul_unary(&x, tensor::UnaryOp::LeakyReluGrad(0.2))))
    });
    group.bench_function("abs 1x16x48x64x128 f32", |b| b.iter(|| black_box(x.abs())));
    group.bench_function("abs backward 1x16x48x64x128 f32", |b| {
        b.iter(|| black_box(g.mul_unary(&x, tensor::UnaryOp::Sign)))
    });
    // Broadcasting along the channels, as softmax and the losses do.
    let planes = Tensor::randn(&[1, 1, 48, 64, 128], 0.0, 1.0, DType::F32, &mut rng);
    group.bench_function("sub 1x16x48x64x128 - 1x1x48x64x128 f32", |b| {
        b.iter(|| black_box(x.sub(&planes)))
    });
    group.finish();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
}

criterion_group! {
    name = kernels;
    config = config();
    targets = warp, batch_norm, elementwise
}
criterion_main!(kernels);

//! Square GEMM through faer, f32 and f64, at n = 512, 1024, 2048.
//! Throughput is reported in "elements" = floating-point operations
//! (2n³ per product), so criterion's Gelem/s reads as GFLOP/s.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::time::Instant;
use tensor::{gemm, DType, Element, Rng, Tensor};

fn bench_type<T: Element>(c: &mut Criterion, dtype: DType) {
    let mut group = c.benchmark_group(format!("gemm_{dtype}"));
    group.sample_size(10);
    for n in [512usize, 1024, 2048] {
        let mut rng = Rng::new(n as u64);
        let a = Tensor::randn(&[n, n], 0.0, 1.0, dtype, &mut rng);
        let b = Tensor::randn(&[n, n], 0.0, 1.0, dtype, &mut rng);
        let (a, b) = (a.as_slice::<T>(), b.as_slice::<T>());
        let mut out = vec![T::default(); n * n];
        let flops = 2 * n * n * n;
        group.throughput(Throughput::Elements(flops as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |bch, &n| {
            bch.iter(|| gemm(n, n, n, a, false, b, false, &mut out, false, true));
        });
        // One plain figure per size, for comparison with the peers' tables.
        let reps = (4 * 1024 * 1024 * 1024 / flops).clamp(1, 20);
        let t = Instant::now();
        for _ in 0..reps {
            gemm(n, n, n, a, false, b, false, &mut out, false, true);
        }
        let secs = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "gemm {dtype} n={n}: {:.2} ms, {:.1} GFLOP/s ({} threads)",
            secs * 1e3,
            flops as f64 / secs / 1e9,
            rayon::current_num_threads()
        );
    }
    group.finish();
}

fn gemm_benches(c: &mut Criterion) {
    bench_type::<f32>(c, DType::F32);
    bench_type::<f64>(c, DType::F64);
}

criterion_group!(benches, gemm_benches);
criterion_main!(benches);

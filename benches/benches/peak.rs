//! The machine's FMA peak in f32: a tight loop of independent fused
//! multiply-adds on every lane of the widest vectors the CPU has, on one
//! thread and on all of rayon's threads at once. Criterion's Gelem/s reads
//! as GFLOP/s (an element is one floating-point operation); a `RESULT` line
//! per case gives the best figure, the ceiling the convolution benchmarks
//! (`conv.rs`, `preset_conv.rs`) compare with.

use std::time::Duration;

use benchmarks::peak::{gflops, Width};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn peak(c: &mut Criterion) {
    let Some(width) = Width::detect() else {
        println!("RESULT fma_peak: this CPU has no AVX2+FMA nor AVX-512");
        return;
    };
    let iters = 4_000_000;
    let all = rayon::current_num_threads();
    let mut group = c.benchmark_group("fma_peak");
    for threads in [1, all] {
        let name = format!("{width:?}/{threads}_threads");
        group.throughput(Throughput::Elements(
            (width.flops(iters) * threads as f64) as u64,
        ));
        let mut best = 0f64;
        group.bench_function(&name, |b| {
            b.iter_custom(|n| {
                let t = std::time::Instant::now();
                for _ in 0..n {
                    best = best.max(gflops(width, threads, iters));
                }
                t.elapsed()
            })
        });
        if best > 0.0 {
            println!(
                "RESULT fma_peak/{name}: best {best:.1} GFLOP/s ({:.1} per thread)",
                best / threads as f64
            );
        }
        if all == 1 {
            break;
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .without_plots();
    targets = peak
}
criterion_main!(benches);

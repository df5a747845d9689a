//! Convolution benchmarks (f32) of issue 3's table, forward and
//! forward+backward (gradients of input and weight), with PyTorch's
//! figures (2 threads, Zen 1) for comparison. Criterion reports the
//! throughput in elements/s, an element being one floating-point operation
//! (so Gelem/s = GFLOP/s); each case also prints a `RESULT` line with its
//! median (and best) time, GFLOP/s and the ratio of its median throughput
//! to PyTorch's and its share of the machine's FMA peak (measured at the
//! start, `benchmarks::peak`), and how many CPUs the process got meanwhile
//! (the machine may be shared). Run one case with a filter, e.g.
//! `-- conv3d_64to32`.

use std::time::{Duration, Instant};

use autograd::{grad, Var};
use benchmarks::peak::measured_peak;
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use tensor::{DType, Rng, Tensor};

#[path = "common/conv_cases.rs"]
mod conv_cases;

use conv_cases::{median, Case, Kind, CASES};

impl Case {
    fn run(&self, x: &Var, w: &Var) -> Var {
        let (s, p, d) = (self.stride, self.padding, self.dilation);
        match self.kind {
            Kind::Conv2d => x.conv2d(w, None, [s; 2], [p; 2], [d; 2]),
            Kind::Conv3d => x.conv3d(w, None, [s; 3], [p; 3], [d; 3]),
            // Output padding 1 doubles each axis, as the model's Deconv3d
            // (`output_shape` counts it).
            Kind::ConvTranspose3d => x.conv_transpose3d(w, None, [s; 3], [p; 3], [1; 3]),
        }
    }
}

/// CPU seconds this process has used (all threads): utime + stime of
/// /proc/self/stat, in ticks of 1/100 s (Linux's USER_HZ). None elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name start at field 3.
    let fields: Vec<&str> = stat[stat.rfind(')')? + 1..].split_whitespace().collect();
    let ticks = |i: usize| fields.get(i - 3)?.parse::<f64>().ok();
    Some((ticks(14)? + ticks(15)?) / 100.0)
}

/// Benchmark `run(state)` as `name`, the state made by `setup` only if
/// the benchmark is selected, then print its median time and throughput.
fn measure<S>(
    c: &mut Criterion,
    name: &str,
    flops: f64,
    torch_ms: Option<f64>,
    peak: Option<f64>,
    setup: impl Fn() -> S,
    run: impl Fn(&S),
) {
    let mut group = c.benchmark_group("conv");
    group.throughput(Throughput::Elements(flops as u64));
    group.sampling_mode(SamplingMode::Flat);
    let mut per_iter = Vec::new();
    let (mut wall, mut cpu, mut done) = (0.0, 0.0, 0u64);
    let mut state = None;
    group.bench_function(name, |b| {
        let state = state.get_or_insert_with(&setup);
        b.iter_custom(|iters| {
            let (t, c) = (Instant::now(), cpu_seconds());
            for _ in 0..iters {
                run(state);
            }
            let d = t.elapsed();
            per_iter.push(d.as_secs_f64() / iters as f64);
            wall += d.as_secs_f64();
            done += iters;
            cpu += cpu_seconds().zip(c).map_or(0.0, |(b, a)| b - a);
            d
        })
    });
    group.finish();
    if per_iter.is_empty() {
        return; // filtered out
    }
    let best = per_iter.iter().copied().fold(f64::INFINITY, f64::min);
    let s = median(per_iter);
    let torch = torch_ms.map_or(String::new(), |t| {
        format!(
            "; PyTorch {t} ms, {:.1} GFLOP/s; throughput ratio {:.2}",
            flops / (t / 1e3) / 1e9,
            t / 1e3 / s
        )
    });
    let share = peak.map_or(String::new(), |p| {
        format!(", {:.0} % of the FMA peak", 100.0 * flops / s / 1e9 / p)
    });
    println!(
        "RESULT {name}: median {:.1} ms, {:.1} GFLOP/s{share} (best {:.1} ms){torch}",
        s * 1e3,
        flops / s / 1e9,
        best * 1e3,
    );
    // The machine is shared: how much CPU the runs got, and what that
    // rate is per CPU-second used.
    if cpu > 0.0 {
        println!(
            "RESULT {name}: used {:.2} CPUs on average; {:.1} GFLOP per CPU-second",
            cpu / wall,
            flops * done as f64 / cpu / 1e9,
        );
    }
}

fn benches(c: &mut Criterion) {
    // The machine's FMA peak on the threads the convolutions use.
    let threads = rayon::current_num_threads();
    let peak = measured_peak(threads).map(|(width, p)| {
        println!("RESULT fma_peak: {p:.1} GFLOP/s on {threads} threads ({width:?})");
        p
    });
    // The ceiling on this machine now: one square f32 GEMM on all threads.
    let n = 1024;
    measure(
        c,
        "gemm_1024_reference",
        2.0 * (n * n * n) as f64,
        None,
        peak,
        || {
            let mut rng = Rng::new(0);
            let a = Tensor::randn(&[n, n], 0.0, 1.0, DType::F32, &mut rng);
            let b = Tensor::randn(&[n, n], 0.0, 1.0, DType::F32, &mut rng);
            (a, b)
        },
        |(a, b)| {
            std::hint::black_box(a.matmul(b));
        },
    );
    for case in CASES {
        let y_shape = case.output_shape();
        let flops = case.flops(&y_shape);
        let inputs = || {
            let mut rng = Rng::new(0);
            let x = Tensor::randn(case.input, 0.0, 1.0, DType::F32, &mut rng);
            let w = Tensor::randn(case.weight, 0.0, 0.1, DType::F32, &mut rng);
            let gy = Tensor::randn(&y_shape, 0.0, 1.0, DType::F32, &mut rng);
            (x, w, gy)
        };
        measure(
            c,
            &format!("{}/fwd", case.name),
            flops,
            Some(case.torch_ms.0),
            peak,
            || {
                let (x, w, _) = inputs();
                (Var::constant(x), Var::constant(w))
            },
            |(x, w)| {
                std::hint::black_box(case.run(x, w));
            },
        );
        if let Some(torch) = case.torch_ms.1 {
            // Backward computes the input and the weight gradient, each as
            // costly as the forward.
            measure(
                c,
                &format!("{}/fwd+bwd", case.name),
                3.0 * flops,
                Some(torch),
                peak,
                inputs,
                |(x, w, gy)| {
                    let (xv, wv) = (Var::param(x.clone()), Var::param(w.clone()));
                    let y = case.run(&xv, &wv);
                    std::hint::black_box(grad(&y, gy, &[&xv, &wv]));
                },
            );
        }
    }
}

criterion_group! {
    name = conv;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .without_plots();
    targets = benches
}
criterion_main!(conv);

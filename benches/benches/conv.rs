//! Convolution benchmarks (f32) of issue 3's table, forward and
//! forward+backward (gradients of input and weight), with PyTorch's
//! figures (2 threads, Zen 1) for comparison. Criterion reports the
//! throughput in elements/s, an element being one floating-point operation
//! (so Gelem/s = GFLOP/s); each case also prints a `RESULT` line with its
//! median (and best) time, GFLOP/s and the ratio of its median throughput
//! to PyTorch's, and how many CPUs the process got meanwhile (the machine
//! may be shared). Run one case with a filter, e.g. `-- conv3d_64to32`.

use std::time::{Duration, Instant};

use autograd::{grad, Var};
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use tensor::{DType, Rng, Tensor};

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
    /// PyTorch's forward and forward+backward times, in ms.
    torch_ms: (f64, Option<f64>),
}

const CASES: &[Case] = &[
    Case {
        name: "conv2d_7x7_s2_p3",
        kind: Kind::Conv2d,
        input: &[2, 3, 256, 512],
        weight: &[64, 3, 7, 7],
        stride: 2,
        padding: 3,
        dilation: 1,
        torch_ms: (23.0, Some(104.0)),
    },
    Case {
        name: "conv2d_3x3_p1",
        kind: Kind::Conv2d,
        input: &[2, 64, 64, 128],
        weight: &[64, 64, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
        torch_ms: (14.4, Some(49.8)),
    },
    Case {
        name: "conv2d_1x1",
        kind: Kind::Conv2d,
        input: &[2, 256, 64, 128],
        weight: &[64, 256, 1, 1],
        stride: 1,
        padding: 0,
        dilation: 1,
        torch_ms: (8.8, Some(38.1)),
    },
    Case {
        name: "conv2d_3x3_d2_p2",
        kind: Kind::Conv2d,
        input: &[2, 256, 32, 64],
        weight: &[256, 256, 3, 3],
        stride: 1,
        padding: 2,
        dilation: 2,
        torch_ms: (53.6, Some(180.0)),
    },
    Case {
        name: "conv3d_64to32",
        kind: Kind::Conv3d,
        input: &[1, 64, 48, 64, 128],
        weight: &[32, 64, 3, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
        torch_ms: (546.0, Some(2238.0)),
    },
    Case {
        name: "conv3d_32to32",
        kind: Kind::Conv3d,
        input: &[1, 32, 48, 64, 128],
        weight: &[32, 32, 3, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
        torch_ms: (285.0, Some(1109.0)),
    },
    Case {
        name: "conv_transpose3d_s2",
        kind: Kind::ConvTranspose3d,
        input: &[1, 64, 24, 32, 64],
        weight: &[64, 32, 3, 3, 3],
        stride: 2,
        padding: 1,
        dilation: 1,
        torch_ms: (148.0, None),
    },
];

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
            // Each output value sums C_in·k products (weight C_out × C_in × k).
            Kind::Conv2d | Kind::Conv3d => {
                2.0 * (y_shape.iter().product::<usize>() * self.weight[1] * k) as f64
            }
            // Each input value is spread over k values of each output
            // channel (weight C_in × C_out × k).
            Kind::ConvTranspose3d => {
                2.0 * (self.input.iter().product::<usize>() * self.weight[1] * k) as f64
            }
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

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Benchmark `run(state)` as `name`, the state made by `setup` only if
/// the benchmark is selected, then print its median time and throughput.
fn measure<S>(
    c: &mut Criterion,
    name: &str,
    flops: f64,
    torch_ms: Option<f64>,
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
    println!(
        "RESULT {name}: median {:.1} ms, {:.1} GFLOP/s (best {:.1} ms){torch}",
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
    // The ceiling on this machine now: one square f32 GEMM on all threads.
    let n = 1024;
    measure(
        c,
        "gemm_1024_reference",
        2.0 * (n * n * n) as f64,
        None,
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

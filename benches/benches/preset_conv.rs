//! Every convolution shape of both presets' training step (batch 1, a
//! 128×256 crop; `common/preset_convs.rs`), forward and backward (the
//! input and the weight gradient), in f32, beside the machine's FMA peak
//! measured at the start on as many threads as the convolutions use.
//! Criterion's Gelem/s reads as GFLOP/s (an element is one floating-point
//! operation). Each case prints a `RESULT` line: median time, GFLOP/s, its
//! percent of the peak, and how many calls of it a training step makes;
//! each preset ends with the sums over its step (calls × median), so the
//! convolutions' share of the step and their overall percent of peak read
//! off one line. Run one preset with a filter, e.g. `-- tiny/`.

use std::time::{Duration, Instant};

use benchmarks::peak::measured_peak;
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use tensor::{ConvParams, DType, Rng, Tensor};

// Its geometry (output shape, FLOPs); its table of cases is conv.rs's.
#[allow(dead_code)]
#[path = "common/conv_cases.rs"]
mod conv_cases;
#[path = "common/preset_convs.rs"]
mod preset_convs;

use conv_cases::{median, Case, Kind};
use preset_convs::{PresetConv, PAPER, TINY};

impl PresetConv {
    fn case(&self) -> Case {
        Case {
            name: "",
            kind: self.kind,
            input: self.input,
            weight: self.weight,
            stride: self.stride,
            padding: self.padding,
            dilation: self.dilation,
            torch_ms: (0.0, None),
        }
    }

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

    fn name(&self, preset: &str) -> String {
        let dims = |v: &[usize]| {
            v.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join("x")
        };
        let kind = match self.kind {
            Kind::Conv2d => "conv2d",
            Kind::Conv3d => "conv3d",
            Kind::ConvTranspose3d => "convT3d",
        };
        format!(
            "{preset}/{kind}_{}_w{}_s{}p{}d{}",
            dims(self.input),
            dims(self.weight),
            self.stride,
            self.padding,
            self.dilation
        )
    }
}

/// Median seconds per call of `run`, benchmarked as `name`; None when the
/// filter leaves it out.
fn measure(c: &mut Criterion, name: &str, flops: f64, run: impl Fn()) -> Option<f64> {
    let mut group = c.benchmark_group("preset_conv");
    group.throughput(Throughput::Elements(flops as u64));
    group.sampling_mode(SamplingMode::Flat);
    let mut per_iter = Vec::new();
    group.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                run();
            }
            let d = t.elapsed();
            per_iter.push(d.as_secs_f64() / iters as f64);
            d
        })
    });
    group.finish();
    (!per_iter.is_empty()).then(|| median(per_iter))
}

/// Sums over a preset's step: FLOPs and seconds (calls × median).
#[derive(Default)]
struct Totals {
    flops: f64,
    secs: f64,
}

impl Totals {
    fn add(&mut self, flops: f64, secs: f64, calls: usize) {
        self.flops += flops * calls as f64;
        self.secs += secs * calls as f64;
    }
}

fn benches(c: &mut Criterion) {
    let threads = rayon::current_num_threads();
    let peak = measured_peak(threads);
    match peak {
        Some((width, p)) => {
            println!("RESULT fma_peak: {p:.1} GFLOP/s on {threads} threads ({width:?})")
        }
        None => println!("RESULT fma_peak: none (no AVX2+FMA nor AVX-512)"),
    }
    let pct = |gflops: f64| {
        peak.map_or(String::new(), |(_, p)| {
            format!(", {:.0} % of peak", 100.0 * gflops / p)
        })
    };
    for (preset, convs) in [("tiny", TINY), ("paper", PAPER)] {
        let (mut fwd, mut bwd) = (Totals::default(), Totals::default());
        for conv in convs {
            let case = conv.case();
            let y_shape = case.output_shape();
            let flops = case.flops(&y_shape);
            let mut rng = Rng::new(0);
            let x = Tensor::randn(conv.input, 0.0, 1.0, DType::F32, &mut rng);
            let w = Tensor::randn(conv.weight, 0.0, 0.1, DType::F32, &mut rng);
            let gy = Tensor::randn(&y_shape, 0.0, 1.0, DType::F32, &mut rng);
            let name = conv.name(preset);
            for (pass, f, totals) in [("fwd", flops, &mut fwd), ("bwd", 2.0 * flops, &mut bwd)] {
                let full = format!("{name}/{pass}");
                let secs = if pass == "fwd" {
                    measure(c, &full, f, || drop(conv.forward(&x, &w)))
                } else {
                    measure(c, &full, f, || drop(conv.backward(&x, &w, &gy)))
                };
                let Some(s) = secs else { continue };
                let g = f / s / 1e9;
                println!(
                    "RESULT {full}: median {:.3} ms, {g:.1} GFLOP/s{}; {} calls a step",
                    s * 1e3,
                    pct(g),
                    conv.calls
                );
                totals.add(f, s, conv.calls);
            }
        }
        for (pass, t) in [("fwd", &fwd), ("bwd", &bwd)] {
            if t.secs > 0.0 {
                let g = t.flops / t.secs / 1e9;
                println!(
                    "RESULT {preset} step's convolutions, {pass}: {:.1} ms, {:.2} GFLOP, {g:.1} GFLOP/s{}",
                    t.secs * 1e3,
                    t.flops / 1e9,
                    pct(g)
                );
            }
        }
    }
}

criterion_group! {
    name = preset_conv;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .without_plots();
    targets = benches
}
criterion_main!(preset_conv);

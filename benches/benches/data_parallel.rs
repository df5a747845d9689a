//! Data-parallel training on CPU threads (issue 10): training steps of the
//! tiny preset (forward, losses, backward with gradients averaged over the
//! replicas, Adam) on generated 128×256 pairs, one pair per replica, for 1
//! and 2 replicas of one thread each, and 1 replica of 2 threads.
//! Criterion reports the throughput in elements/s, an element being one
//! image pair; each case prints a `RESULT` line with its median step time
//! and pairs/s, and the end the scaling efficiency of 2 replicas over 1,
//! pairs/s(2) / (2 · pairs/s(1)), each replica on a thread of its own as
//! each would be on a GPU of its own. The machine may be shared: each case
//! says how many CPUs it got and how many pairs it trained per CPU-second,
//! and the end also compares those (what the replicas' communication and
//! waiting cost, whatever the cores the process got).

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use dispsegnet::data::synth::{generate, SynthConfig};
use dispsegnet::data::StereoSample;
use dispsegnet::loss::Loss;
use dispsegnet::model::DispSegNet;
use dispsegnet::train::replicas::optimizer;
use dispsegnet::train::{ParallelConfig, Replicas, TrainConfig};
use layers::Module;

const SIZE: (usize, usize) = (128, 256);

/// CPU seconds this process has used (all threads): utime + stime of
/// /proc/self/stat, in ticks of 1/100 s (Linux's USER_HZ). None elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat[stat.rfind(')')? + 1..].split_whitespace().collect();
    let ticks = |i: usize| fields.get(i - 3)?.parse::<f64>().ok();
    Some((ticks(14)? + ticks(15)?) / 100.0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn pairs(n: usize) -> Vec<StereoSample> {
    let synth = SynthConfig::new(SIZE.0, SIZE.1);
    (0..n)
        .map(|i| generate(&synth, 0, i as u64).to_sample(&format!("{i:06}_10")))
        .collect()
}

/// Pairs per second (from the median step) and pairs per CPU-second of
/// `replicas` replicas with `threads` each, or None where the case is
/// filtered out.
fn measure(c: &mut Criterion, replicas: usize, threads: usize) -> Option<(f64, f64)> {
    let name = format!(
        "tiny_{}x{}/{replicas}_replicas_x_{threads}_threads",
        SIZE.0, SIZE.1
    );
    let mut group = c.benchmark_group("data_parallel");
    group.throughput(Throughput::Elements(replicas as u64));
    group.sampling_mode(SamplingMode::Flat);
    let mut per_step = Vec::new();
    let (mut wall, mut cpu, mut steps) = (0.0, 0.0, 0);
    let mut state = None;
    group.bench_function(&name, |b| {
        let (model, adam, reps, samples) = state.get_or_insert_with(|| {
            let cfg = TrainConfig {
                parallel: ParallelConfig {
                    replicas,
                    sync_bn: false,
                },
                ..Default::default()
            };
            let model = DispSegNet::new(cfg.model_config(), 0).unwrap();
            model.train();
            let mut adam = optimizer(&cfg, &model);
            let loss = Loss::builtin(&cfg.loss_weights()).unwrap();
            let reps = Replicas::start(&cfg, &loss, &model, &mut adam, threads).unwrap();
            (model, adam, reps, pairs(replicas))
        });
        b.iter_custom(|iters| {
            let (t, c) = (Instant::now(), cpu_seconds());
            for _ in 0..iters {
                let out = reps.step(model, samples.clone()).unwrap();
                assert!(out.problem.is_none(), "{:?}", out.problem);
                adam.step();
                adam.zero_grad();
            }
            let d = t.elapsed();
            per_step.push(d.as_secs_f64() / iters as f64);
            wall += d.as_secs_f64();
            steps += iters;
            cpu += cpu_seconds().zip(c).map_or(0.0, |(b, a)| b - a);
            d
        })
    });
    group.finish();
    if per_step.is_empty() {
        return None;
    }
    let s = median(per_step);
    let per_cpu_second = (steps as usize * replicas) as f64 / cpu;
    println!(
        "RESULT {name}: median step {:.0} ms, {:.2} pairs/s; used {:.2} CPUs on average, {per_cpu_second:.2} pairs per CPU-second",
        s * 1e3,
        replicas as f64 / s,
        cpu / wall
    );
    Some((replicas as f64 / s, per_cpu_second))
}

fn benches(c: &mut Criterion) {
    let one = measure(c, 1, 1);
    let two = measure(c, 2, 1);
    measure(c, 1, 2);
    if let (Some((ips1, cpu1)), Some((ips2, cpu2))) = (one, two) {
        println!(
            "RESULT scaling: 1 replica {ips1:.2} pairs/s, 2 replicas {ips2:.2} pairs/s, efficiency {:.0}% (ideal 100%: each replica on cores of its own); per CPU-second {:.0}% of 1 replica's",
            100.0 * ips2 / (2.0 * ips1),
            100.0 * cpu2 / cpu1
        );
    }
}

criterion_group! {
    name = data_parallel;
    config = Criterion::default().sample_size(10);
    targets = benches
}
criterion_main!(data_parallel);

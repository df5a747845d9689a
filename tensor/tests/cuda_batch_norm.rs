//! Batch normalisation on CUDA against its CPU twin: statistics, output,
//! running-statistics update, evaluation and the backward pass.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand, tolerance};
use tensor::{DType, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// 4-D and 5-D inputs: the model's kinds of layer scaled down, planes
/// large enough for several partial sums per channel, one value per plane
/// (a batch of several), a batch of one.
const SHAPES: [&[usize]; 7] = [
    &[2, 8, 12, 20],
    &[1, 4, 6, 12, 20],
    &[1, 3, 64, 80],
    &[2, 2, 8, 64, 64],
    &[5, 3, 1, 1],
    &[1, 2, 1, 1, 7],
    &[3, 70, 2, 3],
];

fn params(c: usize, dt: DType, seed: u64) -> (Tensor, Tensor, Tensor, Tensor) {
    let w = rand(&[c], dt, seed).affine(0.5, 1.0);
    let b = rand(&[c], dt, seed + 1);
    let rm = rand(&[c], dt, seed + 2);
    let rv = rand(&[c], dt, seed + 3).affine(0.4, 1.0);
    (w, b, rm, rv)
}

/// Statistics are f64 sums on both sides: they agree far beyond the
/// element type's precision.
const STATS_RTOL: f64 = 1e-11;

#[test]
fn training_matches_cpu_statistics_output_running_update_and_gradients() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, shape) in SHAPES.iter().enumerate() {
            let seed = 10 * i as u64;
            let name = format!("batch_norm train {shape:?} {dt}");
            // An offset mean: the variance must not cancel.
            let x = rand(shape, dt, seed).affine(0.3, 2.5);
            let (w, b, rm, rv) = params(shape[1], dt, seed + 1);
            let on = |t: &Tensor| t.to_device(dev);
            let (y, st) = x.batch_norm_train(&w, &b, 1e-5);
            let (yg, sg) = on(&x).batch_norm_train(&on(&w), &on(&b), 1e-5);
            assert_eq!(sg.mean.device(), dev, "{name}: statistics stay on the GPU");
            assert_eq!(sg.count, st.count);
            assert_close(&format!("{name} output"), &y, &yg, tolerance(dt) * 4.0);
            assert_close(&format!("{name} mean"), &st.mean, &sg.mean, STATS_RTOL);
            assert_close(&format!("{name} var"), &st.var, &sg.var, STATS_RTOL);
            assert_close(
                &format!("{name} invstd"),
                &st.invstd,
                &sg.invstd,
                STATS_RTOL,
            );

            let (nm, nv) = st.update_running(&rm, &rv, 0.1);
            let (nmg, nvg) = sg.update_running(&on(&rm), &on(&rv), 0.1);
            assert_eq!(nmg.device(), dev);
            assert_close(&format!("{name} running mean"), &nm, &nmg, tolerance(dt));
            assert_close(&format!("{name} running var"), &nv, &nvg, tolerance(dt));

            let g = rand(shape, dt, seed + 7);
            for batch_stats in [true, false] {
                let (gx, gw, gb) = x.batch_norm_backward(&g, &st.mean, &st.invstd, &w, batch_stats);
                let (gxg, gwg, gbg) =
                    on(&x).batch_norm_backward(&on(&g), &sg.mean, &sg.invstd, &on(&w), batch_stats);
                let what = format!("{name} backward batch_stats={batch_stats}");
                assert_close(&format!("{what} x"), &gx, &gxg, tolerance(dt) * 10.0);
                assert_close(&format!("{what} weight"), &gw, &gwg, tolerance(dt));
                assert_close(&format!("{what} bias"), &gb, &gbg, tolerance(dt));
            }
        }
    }
}

#[test]
fn evaluation_matches_cpu_with_running_statistics() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, shape) in SHAPES.iter().enumerate() {
            let seed = 100 + 10 * i as u64;
            let x = rand(shape, dt, seed);
            let (w, b, rm, rv) = params(shape[1], dt, seed + 1);
            let on = |t: &Tensor| t.to_device(dev);
            let (mean, invstd) = (rm.to_dtype(DType::F64), rv.batch_norm_invstd(1e-5));
            let (mg, ig) = (
                on(&rm).to_dtype(DType::F64),
                on(&rv).batch_norm_invstd(1e-5),
            );
            assert_eq!(ig.device(), dev);
            assert_close(&format!("invstd {shape:?} {dt}"), &invstd, &ig, 1e-14);
            let y = x.batch_norm_apply(&mean, &invstd, &w, &b);
            let yg = on(&x).batch_norm_apply(&mg, &ig, &on(&w), &on(&b));
            assert_close(
                &format!("batch_norm eval {shape:?} {dt}"),
                &y,
                &yg,
                tolerance(dt) * 4.0,
            );
        }
    }
}

#[test]
fn statistics_on_another_device_are_refused() {
    let Some(dev) = gpu() else { return };
    let x = rand(&[2, 3, 4, 4], DType::F32, 1);
    let (w, b, rm, rv) = params(3, DType::F32, 2);
    let (_, st) = x
        .to_device(dev)
        .batch_norm_train(&w.to_device(dev), &b.to_device(dev), 1e-5);
    let r = std::panic::catch_unwind(|| st.update_running(&rm, &rv, 0.1));
    assert!(
        r.is_err(),
        "GPU statistics with host running statistics must panic"
    );
    let xg = x.to_device(dev);
    let r = std::panic::catch_unwind(|| {
        xg.batch_norm_apply(&st.mean, &st.invstd, &w, &b.to_device(dev))
    });
    assert!(r.is_err(), "a host weight for a GPU input must panic");
}

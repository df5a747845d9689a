//! Softmax and log-softmax, forward and backward, on CUDA against their
//! CPU twins, along contiguous rows and strided dimensions.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, assert_close_elementwise, gpu, rand, tolerance};
use tensor::{DType, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// (shape, dim): rows short and long (warp and block kernels), strided
/// dims (dim 1 of an N×D×H×W cost volume), size-1 and size-0 dims.
const CASES: &[(&[usize], isize)] = &[
    (&[4, 10], -1),
    (&[3, 1000], 1),
    (&[2, 5000], 1),
    (&[7, 33], 0),
    (&[2, 48, 32, 64], 1),
    (&[1, 192, 16, 40], 1),
    (&[2, 3, 4, 5], 2),
    (&[5, 1], 1),
    (&[1, 6], 0),
    (&[3, 0, 4], 2),
    (&[3, 0, 4], 1),
];

#[test]
fn softmax_forward_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, (shape, dim)) in CASES.iter().enumerate() {
            // Spread values so the maxima matter.
            let x = rand(shape, dt, 700 + i as u64).mul_scalar(8.0);
            let g = x.to_device(dev);
            let what = format!("{shape:?} dim {dim} {dt}");
            let (s, gs) = (x.softmax(*dim), g.softmax(*dim));
            assert_eq!(gs.device(), dev);
            assert_close(&format!("softmax {what}"), &s, &gs, tolerance(dt) * 2.0);
            // Probabilities span e^±16 (down to about 1e-11 in a row of
            // 5000): each one against its own value, with no floor under
            // the small ones (none is near f32's underflow).
            assert_close_elementwise(
                &format!("softmax {what}, element by element"),
                &s,
                &gs,
                tolerance(dt) * 10.0,
                0.0,
            );
            assert_close(
                &format!("log_softmax {what}"),
                &x.log_softmax(*dim),
                &g.log_softmax(*dim),
                tolerance(dt) * 2.0,
            );
        }
    }
}

#[test]
fn softmax_backward_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, (shape, dim)) in CASES.iter().enumerate() {
            let x = rand(shape, dt, 800 + i as u64).mul_scalar(4.0);
            let up = rand(shape, dt, 900 + i as u64);
            let gup = up.to_device(dev);
            let what = format!("{shape:?} dim {dim} {dt}");
            // The same forward output on both sides, so only the backward
            // kernels are compared.
            let y = x.softmax(*dim);
            assert_close(
                &format!("softmax_backward {what}"),
                &y.softmax_backward(&up, *dim),
                &y.to_device(dev).softmax_backward(&gup, *dim),
                tolerance(dt) * 2.0,
            );
            let ly = x.log_softmax(*dim);
            assert_close(
                &format!("log_softmax_backward {what}"),
                &ly.log_softmax_backward(&up, *dim),
                &ly.to_device(dev).log_softmax_backward(&gup, *dim),
                tolerance(dt) * 2.0,
            );
        }
    }
}

/// Like `assert_close`, where equal infinities also match (log-softmax
/// of a -inf entry is -inf).
fn assert_close_or_equal(what: &str, cpu: &Tensor, gpu: &Tensor, rtol: f64) {
    assert_eq!(cpu.shape(), gpu.shape(), "{what}: shapes differ");
    let (a, b) = (cpu.to_vec_f64(), gpu.to_vec_f64());
    let scale = a
        .iter()
        .filter(|x| x.is_finite())
        .fold(0f64, |m, x| m.max(x.abs()))
        .max(1e-30);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        let same = x == y || (x.is_nan() && y.is_nan());
        assert!(
            same || (x - y).abs() <= rtol * scale,
            "{what}: element {i}: cpu {x}, cuda {y} (rtol {rtol}, scale {scale})"
        );
    }
}

/// -inf entries, whole rows of -inf and +inf: the CPU's conventions.
#[test]
fn non_finite_inputs_follow_the_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let inf = f64::INFINITY;
        let rows = [
            [0.5, -inf, 1.0, -inf],
            [-inf, -inf, -inf, -inf],
            [1.0, inf, 2.0, 0.0],
            [f64::NAN, 1.0, 2.0, 3.0],
            [-inf, 3.0, -inf, -inf],
        ];
        let x = Tensor::from_vec(rows.concat(), &[5, 4]).to_dtype(dt);
        let g = x.to_device(dev);
        for dim in [0, 1] {
            assert_close_or_equal(
                &format!("softmax non-finite dim {dim} {dt}"),
                &x.softmax(dim),
                &g.softmax(dim),
                tolerance(dt),
            );
            assert_close_or_equal(
                &format!("log_softmax non-finite dim {dim} {dt}"),
                &x.log_softmax(dim),
                &g.log_softmax(dim),
                tolerance(dt),
            );
        }
        // The same in a long row (block kernel) and a strided column.
        let mut v = rand(&[3000], dt, 11).to_vec_f64();
        v[17] = -inf;
        v[2999] = -inf;
        let long = Tensor::from_vec(v, &[1, 3000]).to_dtype(dt);
        for (t, dim) in [(long.clone(), 1), (long.reshape(&[3000, 1]), 0)] {
            assert_close_or_equal(
                &format!("softmax long with -inf dim {dim} {dt}"),
                &t.softmax(dim),
                &t.to_device(dev).softmax(dim),
                tolerance(dt),
            );
        }
    }
}

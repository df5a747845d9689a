//! Reductions on CUDA against their CPU twins.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand, tolerance};
use tensor::{DType, Device, ReduceOp, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];
const OPS: [ReduceOp; 4] = [ReduceOp::Sum, ReduceOp::Mean, ReduceOp::Max, ReduceOp::Min];

/// Both sides accumulate sums in f64, so only the order of additions
/// differs: f32 results agree to about one rounding of the output. Max and
/// min pick an input value and must be exact.
fn tol(op: ReduceOp, dt: DType) -> f64 {
    match op {
        ReduceOp::Max | ReduceOp::Min => 0.0,
        _ => tolerance(dt),
    }
}

fn check(dev: Device, x: &Tensor, op: ReduceOp, dims: &[isize], keepdim: bool, rtol: f64) {
    let cpu = x.reduce(op, dims, keepdim);
    let cuda = x.to_device(dev).reduce(op, dims, keepdim);
    assert_eq!(cuda.device(), dev);
    assert_close(
        &format!(
            "{op:?} {:?} dims {dims:?} keepdim {keepdim} {}",
            x.shape(),
            x.dtype()
        ),
        &cpu,
        &cuda,
        rtol,
    );
}

#[test]
fn reduce_any_dims_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let cases: &[(&[usize], &[&[isize]])] = &[
        (
            &[2, 3, 4, 5],
            &[
                &[0],
                &[1],
                &[3],
                &[-1],
                &[0, 2],
                &[1, 3],
                &[0, 2, 3],
                &[],
                &[0, 1, 2, 3],
            ],
        ),
        (&[1, 7, 1, 33], &[&[0], &[1, 3], &[2], &[0, 2], &[]]),
        (&[5000, 3], &[&[0], &[1]]),
        (&[3, 5000], &[&[1], &[0]]),
        (&[7, 100_000], &[&[1]]),
        (&[100_000, 7], &[&[0]]),
        (&[2, 16, 64, 96], &[&[0, 2, 3], &[1], &[2, 3]]),
        (&[64, 1500], &[&[1]]),
        (&[1000, 40], &[&[1]]),
        (&[3, 4, 5, 6, 7], &[&[0, 2, 4], &[1, 3], &[0, 1, 3, 4]]),
        (&[9], &[&[0]]),
    ];
    for dt in DTYPES {
        for (i, (shape, dim_sets)) in cases.iter().enumerate() {
            let x = rand(shape, dt, 100 + i as u64);
            for (j, dims) in dim_sets.iter().enumerate() {
                for op in OPS {
                    check(dev, &x, op, dims, j % 2 == 0, tol(op, dt));
                }
            }
        }
    }
}

#[test]
fn empty_and_zero_dim_tensors() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let x = rand(&[3, 0, 4], dt, 7);
        // Sum over an empty dimension: zeros; mean: NaN.
        check(dev, &x, ReduceOp::Sum, &[1], false, 0.0);
        check(dev, &x, ReduceOp::Mean, &[1], true, 0.0);
        // A kept empty dimension: an empty result.
        for op in OPS {
            check(dev, &x, op, &[0], false, 0.0);
            check(dev, &x, op, &[2], true, 0.0);
        }
        let s = Tensor::scalar(2.5, dt);
        check(dev, &s, ReduceOp::Sum, &[], false, 0.0);
        // Max over an empty dimension panics, as on the CPU.
        let g = x.to_device(dev);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| g.max(&[1], false)));
        assert!(r.is_err(), "max over an empty dimension must panic");
    }
}

#[test]
fn max_and_min_propagate_nan() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let mut v = rand(&[4, 300], dt, 8).to_vec_f64();
        v[5] = f64::NAN;
        v[300 + 299] = f64::NAN;
        v[2 * 300 + 17] = f64::NAN;
        let x = Tensor::from_vec(v, &[4, 300]).to_dtype(dt);
        for op in [ReduceOp::Max, ReduceOp::Min] {
            check(dev, &x, op, &[1], false, 0.0);
            check(dev, &x, op, &[0], false, 0.0);
            check(dev, &x, op, &[], false, 0.0);
        }
    }
}

/// Sums of ~10M elements to a scalar (the two-stage path).
#[test]
fn big_sums_to_a_scalar() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        // An offset keeps the sum far from zero, so the comparison is
        // relative to a large result.
        let x = rand(&[10_000_019], dt, 9).add_scalar(0.3);
        let g = x.to_device(dev);
        // f64: the CPU adds in 16K-element sequential chunks, the GPU in a
        // tree; the difference of orders is ~1e-13 relative over 10M values.
        let rtol = if dt == DType::F32 { 1e-6 } else { 1e-11 };
        assert_close(&format!("sum_all {dt}"), &x.sum_all(), &g.sum_all(), rtol);
        assert_close(
            &format!("mean_all {dt}"),
            &x.mean_all(),
            &g.mean_all(),
            rtol,
        );
        assert_close(
            &format!("max_all {dt}"),
            &x.max(&[], false),
            &g.max(&[], false),
            0.0,
        );
        // The same values as rows: sum over the last dim of 4 × 2.5M.
        let x4 = x.narrow(0, 0, 10_000_000).reshape(&[4, 2_500_000]);
        let g4 = g.narrow(0, 0, 10_000_000).reshape(&[4, 2_500_000]);
        assert_close(
            &format!("rows {dt}"),
            &x4.sum(&[1], false),
            &g4.sum(&[1], false),
            rtol,
        );
    }
}

/// Deterministic: the same reduction twice gives the same bits.
#[test]
fn reductions_repeat_exactly() {
    let Some(dev) = gpu() else { return };
    let x = rand(&[3_000_000], DType::F32, 10).to_device(dev);
    let a = x.sum_all().to_vec_f64();
    let b = x.sum_all().to_vec_f64();
    assert_eq!(a, b);
}

#[test]
fn sum_to_shape_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let cases: &[(&[usize], &[usize])] = &[
        (&[4, 3, 5, 6], &[1, 3, 1, 1]),
        (&[4, 3, 5, 6], &[3, 1, 6]),
        (&[4, 3, 5, 6], &[6]),
        (&[4, 3, 5, 6], &[4, 1, 5, 1]),
        (&[4, 3, 5, 6], &[]),
        (&[4, 3, 5, 6], &[4, 3, 5, 6]),
        (&[2, 32, 64, 256], &[1, 32, 1, 1]),
        (&[1, 32, 64, 256], &[1, 32, 1, 1]),
        (&[1000, 64], &[64]),
        (&[100_000, 3], &[3]),
        (&[2, 48, 64, 128], &[48, 1, 1]),
        (&[0, 5], &[5]),
    ];
    for dt in DTYPES {
        for (i, (from, to)) in cases.iter().enumerate() {
            let x = rand(from, dt, 30 + i as u64);
            let cpu = x.sum_to_shape(to);
            let cuda = x.to_device(dev).sum_to_shape(to);
            assert_close(
                &format!("sum_to_shape {from:?} -> {to:?} {dt}"),
                &cpu,
                &cuda,
                tolerance(dt),
            );
        }
    }
}

#[test]
fn argmax_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let cases: &[(&[usize], isize)] = &[
        (&[2, 3, 4, 5], 0),
        (&[2, 3, 4, 5], 1),
        (&[2, 3, 4, 5], -1),
        (&[7, 1000], 1),
        (&[1000, 7], 0),
        (&[5, 40], 1),
        (&[3, 1, 4], 1),
        (&[2, 19, 32, 32], 1),
        (&[0, 6], 1),
    ];
    for dt in DTYPES {
        for (i, (shape, dim)) in cases.iter().enumerate() {
            // Coarse values: many ties, where the first index must win.
            let x = rand(shape, dt, 50 + i as u64).sign();
            let y = rand(shape, dt, 60 + i as u64);
            for (what, t) in [("ties", &x), ("random", &y)] {
                for keepdim in [false, true] {
                    let cpu = t.argmax(*dim, keepdim);
                    let cuda = t.to_device(dev).argmax(*dim, keepdim);
                    assert_close(
                        &format!("argmax {what} {shape:?} dim {dim} {dt}"),
                        &cpu,
                        &cuda,
                        0.0,
                    );
                }
            }
        }
        // NaN: the first NaN wins.
        let mut v = rand(&[3, 100], dt, 70).to_vec_f64();
        v[40] = f64::NAN;
        v[90] = f64::NAN;
        v[100 + 3] = f64::NAN;
        v[200 + 99] = f64::NAN;
        let x = Tensor::from_vec(v, &[3, 100]).to_dtype(dt);
        for dim in [0, 1] {
            assert_close(
                &format!("argmax nan dim {dim} {dt}"),
                &x.argmax(dim, false),
                &x.to_device(dev).argmax(dim, false),
                0.0,
            );
        }
    }
}

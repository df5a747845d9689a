//! Element-wise ops on CUDA against their CPU twins.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, close_or_same_non_finite, gpu, largest_finite, rand, tolerance};
use tensor::{BinaryOp, DType, Device, Tensor, UnaryOp};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// The comparison itself (no GPU needed): equal infinities are equal and
/// leave the scale to the finite values; a different infinity, a finite
/// value against an infinite one, or NaN against a number is a difference.
#[test]
fn the_comparison_takes_equal_infinities_as_equal() {
    let (inf, nan) = (f64::INFINITY, f64::NAN);
    assert!(close_or_same_non_finite(-inf, -inf, 0.0));
    assert!(close_or_same_non_finite(nan, nan, 0.0));
    assert!(!close_or_same_non_finite(inf, -inf, 1e30));
    assert!(!close_or_same_non_finite(inf, 1.0, 1e30));
    assert!(!close_or_same_non_finite(1.0, inf, 1e30));
    assert!(!close_or_same_non_finite(1.0, nan, 1e30));
    assert!(!close_or_same_non_finite(nan, 1.0, 1e30));
    assert_eq!(largest_finite(&[-inf, 2.0, nan, -3.0]), 3.0);
    let cpu = Tensor::from_vec(vec![-inf, 1.0, 2.0], &[3]);
    assert_close("same infinity", &cpu, &cpu.clone(), 1e-12);
    let off = Tensor::from_vec(vec![-inf, 1.0, 2.001], &[3]);
    let caught = std::panic::catch_unwind(|| assert_close("off", &cpu, &off, 1e-5));
    assert!(
        caught.is_err(),
        "a finite difference beside an infinity went unseen"
    );
}

#[test]
fn copies_round_trip_and_fill() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let x = rand(&[3, 5, 7], dt, 1);
        let g = x.to_device(dev);
        assert_eq!(g.device(), dev);
        assert_eq!(g.to_device(Device::Cpu).to_vec_f64(), x.to_vec_f64());
        assert_eq!(g.full_like(2.5).to_vec_f64(), vec![2.5; 105]);
        assert_eq!(g.zeros_like().to_vec_f64(), vec![0.0; 105]);
        let other = if dt == DType::F32 {
            DType::F64
        } else {
            DType::F32
        };
        assert_close("cast", &x.to_dtype(other), &g.to_dtype(other), 1e-7);
        // An empty tensor travels too.
        let e = Tensor::zeros(&[0, 4], dt).to_device(dev);
        assert_eq!(e.shape(), &[0, 4]);
        assert!(e.to_vec_f64().is_empty());
    }
}

#[test]
fn unary_ops_match_cpu() {
    let Some(dev) = gpu() else { return };
    let ops = [
        UnaryOp::Neg,
        UnaryOp::Exp,
        UnaryOp::Log,
        UnaryOp::Abs,
        UnaryOp::Sqrt,
        UnaryOp::Recip,
        UnaryOp::Square,
        UnaryOp::Sign,
        UnaryOp::Powf(1.7),
        UnaryOp::Clamp(-0.3, 0.4),
        UnaryOp::Affine(2.0, -0.5),
        UnaryOp::LeakyRelu(0.2),
        UnaryOp::LeakyReluGrad(0.2),
        UnaryOp::InRange(-0.3, 0.4),
    ];
    for dt in DTYPES {
        // Positive inputs for log, sqrt and powf; mixed signs for the rest.
        let mixed = rand(&[4, 1000], dt, 2);
        let positive = mixed.abs().add_scalar(0.1);
        for op in ops {
            let x = match op {
                UnaryOp::Log | UnaryOp::Sqrt | UnaryOp::Powf(_) => &positive,
                _ => &mixed,
            };
            let cpu = x.unary(op);
            let cuda = x.to_device(dev).unary(op);
            assert_close(&format!("{op:?} {dt}"), &cpu, &cuda, tolerance(dt) * 4.0);
        }
    }
}

#[test]
fn mul_unary_matches_cpu_and_the_composed_ops() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let (g, x) = (rand(&[3, 700], dt, 5), rand(&[3, 700], dt, 6));
        let (gc, xc) = (g.to_device(dev), x.to_device(dev));
        for op in [
            UnaryOp::LeakyReluGrad(0.2),
            UnaryOp::Sign,
            UnaryOp::InRange(-0.3, 0.4),
        ] {
            let cpu = g.mul_unary(&x, op);
            assert_eq!(cpu.to_vec_f64(), g.mul(&x.unary(op)).to_vec_f64(), "{op:?}");
            assert_close(
                &format!("mul_unary {op:?} {dt}"),
                &cpu,
                &gc.mul_unary(&xc, op),
                0.0,
            );
        }
        // Shapes that broadcast take the composed path.
        let row = rand(&[1, 700], dt, 7);
        let op = UnaryOp::Sign;
        assert_close(
            "mul_unary broadcast",
            &g.mul_unary(&row, op),
            &gc.mul_unary(&row.to_device(dev), op),
            tolerance(dt),
        );
    }
}

#[test]
fn binary_ops_broadcast_like_cpu() {
    let Some(dev) = gpu() else { return };
    let ops = [
        BinaryOp::Add,
        BinaryOp::Sub,
        BinaryOp::Mul,
        BinaryOp::Div,
        BinaryOp::Maximum,
        BinaryOp::Minimum,
        BinaryOp::Eq,
        BinaryOp::Ne,
        BinaryOp::Lt,
        BinaryOp::Le,
        BinaryOp::Gt,
        BinaryOp::Ge,
    ];
    let shapes: [(&[usize], &[usize]); 4] = [
        (&[2, 3, 4], &[2, 3, 4]),
        (&[2, 3, 4], &[4]),
        (&[2, 1, 4], &[1, 3, 1]),
        (&[5, 1, 1, 6], &[2, 3, 1]),
    ];
    for dt in DTYPES {
        for (i, (sa, sb)) in shapes.iter().enumerate() {
            // Ties for max/min and the comparisons: both sides draw from the
            // same five values, so many pairs of elements are equal.
            let a = five_values(sa, dt, i);
            let b = five_values(sb, dt, 3 * i + 1);
            for op in ops {
                let cpu = a.binary(&b, op);
                let cuda = a.to_device(dev).binary(&b.to_device(dev), op);
                assert_close(
                    &format!("{op:?} {sa:?}×{sb:?} {dt}"),
                    &cpu,
                    &cuda,
                    tolerance(dt),
                );
            }
        }
    }
}

/// Values from {−0.5, −0.25, 0, 0.25, 0.5} in a pattern set by `offset`.
fn five_values(shape: &[usize], dt: DType, offset: usize) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f64> = (0..n)
        .map(|k| ((k * 7 + offset) % 5) as f64 * 0.25 - 0.5)
        .collect();
    Tensor::from_vec(v, shape).to_dtype(dt)
}

#[test]
fn where_cond_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let c = rand(&[3, 1, 5], dt, 3).gt(&Tensor::scalar(0.0, dt));
        let a = rand(&[1, 4, 5], dt, 4);
        let b = rand(&[5], dt, 5);
        let cpu = Tensor::where_cond(&c, &a, &b);
        let cuda = Tensor::where_cond(&c.to_device(dev), &a.to_device(dev), &b.to_device(dev));
        assert_close(&format!("where {dt}"), &cpu, &cuda, 0.0);
    }
}

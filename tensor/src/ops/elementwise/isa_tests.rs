//! The element-wise loops give the same bits on every vector-width path
//! the CPU has (`cpu::isa`) as on the portable one, special values
//! included, for both element types.

use super::{binary_scalar, map_isa, mul_map_isa, zip_isa};
use crate::cpu::isa::Isa;
use crate::descriptors::{BinaryOp, UnaryOp};
use crate::dtype::Element;
use crate::{DType, Rng, Tensor};

/// Random values with the special ones spread through them, an odd count
/// so the loops have vector bodies and scalar tails.
fn values<T: Element>(seed: u64) -> Vec<T> {
    let mut rng = Rng::new(seed);
    let t = Tensor::randn(&[1031], 0.0, 3.0, DType::F64, &mut rng);
    let mut v: Vec<f64> = t.to_vec_f64();
    let special = [
        0.0,
        -0.0,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        1e-310,
        -1e-40,
        1.0,
        -1.0,
    ];
    for (i, s) in special.into_iter().enumerate() {
        v[i * 97 + seed as usize] = s;
    }
    v.into_iter().map(T::from_f64_lossy).collect()
}

/// Equal bits, or both NaN (a NaN's payload is not part of the result).
fn same<T: Element>(what: &str, isa: Isa, got: &[T], want: &[T]) {
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        let (a, b) = (a.to_f64_lossy(), b.to_f64_lossy());
        assert!(
            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
            "{what} on {isa:?}, value {i}: {a:e}, portable {b:e}"
        );
    }
}

fn check<T: Element>() {
    let (x, y, g) = (values::<T>(1), values::<T>(2), values::<T>(3));
    let n = x.len();
    let unary = [
        UnaryOp::Neg,
        UnaryOp::Exp,
        UnaryOp::Abs,
        UnaryOp::Sqrt,
        UnaryOp::Recip,
        UnaryOp::Square,
        UnaryOp::Sign,
        UnaryOp::Clamp(-1.5, 2.0),
        UnaryOp::Affine(0.7, -0.3),
        UnaryOp::LeakyRelu(0.2),
        UnaryOp::LeakyReluGrad(0.2),
        UnaryOp::InRange(-1.0, 1.0),
    ];
    let binary = [
        BinaryOp::Add,
        BinaryOp::Sub,
        BinaryOp::Mul,
        BinaryOp::Div,
        BinaryOp::Maximum,
        BinaryOp::Minimum,
        BinaryOp::Lt,
        BinaryOp::Ge,
    ];
    for isa in Isa::all_supported() {
        for op in unary {
            let run = |isa: Isa| {
                let mut out = vec![T::zero(); n];
                with_unary_fn!(op, T, f => map_isa(isa, &x, &mut out, f));
                let mut prod = vec![T::zero(); n];
                with_unary_fn!(op, T, f => mul_map_isa(isa, &g, &x, &mut prod, f));
                (out, prod)
            };
            let ((a, pa), (b, pb)) = (run(isa), run(Isa::Portable));
            same(&format!("{op:?} {}", T::DTYPE), isa, &a, &b);
            same(&format!("g·{op:?} {}", T::DTYPE), isa, &pa, &pb);
        }
        for op in binary {
            let run = |isa: Isa| {
                let mut out = vec![T::zero(); n];
                with_binary_fn!(op, T, f => zip_isa(isa, &x, &y, &mut out, f));
                out
            };
            same(
                &format!("{op:?} {}", T::DTYPE),
                isa,
                &run(isa),
                &run(Isa::Portable),
            );
        }
    }
}

#[test]
fn same_bits_on_every_path() {
    check::<f32>();
    check::<f64>();
}

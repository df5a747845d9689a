//! Element-wise kernels on the host: unary maps (one loop per op), binary
//! ops on equal shapes and broadcast, `where`. The same-shape loops run at
//! the CPU's widest vector width (`cpu::isa`).

use crate::cpu::isa::{isa_dispatch, Isa};
use crate::cpu::par::{for_each_chunk, PAR_CHUNK};
use crate::descriptors::{BinaryOp, UnaryOp};
use crate::dtype::Element;
use crate::shape::broadcast_strides;

/// Evaluate `$body` with `$f` bound to the scalar function of `$op` on
/// element type `$T`: one closure type per op, so each loop that `$body`
/// runs is compiled per op, with no match per element (and vectorised
/// where the op allows). The closures own their constants (`move`):
/// constants read through a reference were reloaded for every element,
/// which kept `sign`'s loop scalar and 3× slower.
macro_rules! with_unary_fn {
    ($op:expr, $T:ty, $f:ident => $body:expr) => {{
        let c = |v: f64| <$T>::from_f64_lossy(v);
        let (zero, one) = (<$T>::zero(), <$T>::one());
        macro_rules! bind {
            ($scalar:expr) => {{
                let $f = $scalar;
                $body
            }};
        }
        match $op {
            UnaryOp::Neg => bind!(move |x: $T| -x),
            UnaryOp::Exp => bind!(move |x: $T| x.exp()),
            UnaryOp::Log => bind!(move |x: $T| x.ln()),
            UnaryOp::Abs => bind!(move |x: $T| x.abs()),
            UnaryOp::Sqrt => bind!(move |x: $T| x.sqrt()),
            UnaryOp::Recip => bind!(move |x: $T| x.recip()),
            UnaryOp::Square => bind!(move |x: $T| x * x),
            UnaryOp::Sign => bind!(move |x: $T| if x > zero {
                one
            } else if x < zero {
                -one
            } else {
                zero
            }),
            UnaryOp::Powf(p) => {
                let p = c(p);
                bind!(move |x: $T| x.powf(p))
            }
            UnaryOp::Clamp(lo, hi) => {
                let (lo, hi) = (c(lo), c(hi));
                bind!(move |x: $T| x.max(lo).min(hi))
            }
            UnaryOp::Affine(a, b) => {
                let (a, b) = (c(a), c(b));
                bind!(move |x: $T| x * a + b)
            }
            // x·(1 or slope): a product with a selected factor vectorises.
            UnaryOp::LeakyRelu(slope) => {
                let slope = c(slope);
                bind!(move |x: $T| x * if x > zero { one } else { slope })
            }
            UnaryOp::LeakyReluGrad(slope) => {
                let slope = c(slope);
                bind!(move |x: $T| if x > zero { one } else { slope })
            }
            UnaryOp::InRange(lo, hi) => {
                let (lo, hi) = (c(lo), c(hi));
                bind!(move |x: $T| if x >= lo && x <= hi { one } else { zero })
            }
        }
    }};
}

#[inline(always)]
fn binary_scalar<T: Element>(op: BinaryOp, x: T, y: T) -> T {
    let b = |v: bool| if v { T::one() } else { T::zero() };
    match op {
        BinaryOp::Add => x + y,
        BinaryOp::Sub => x - y,
        BinaryOp::Mul => x * y,
        BinaryOp::Div => x / y,
        // NaN propagates, as in PyTorch.
        BinaryOp::Maximum => {
            if x.is_nan() || x > y {
                x
            } else {
                y
            }
        }
        BinaryOp::Minimum => {
            if x.is_nan() || x < y {
                x
            } else {
                y
            }
        }
        BinaryOp::Eq => b(x == y),
        BinaryOp::Ne => b(x != y),
        BinaryOp::Lt => b(x < y),
        BinaryOp::Le => b(x <= y),
        BinaryOp::Gt => b(x > y),
        BinaryOp::Ge => b(x >= y),
    }
}

/// `out[i] = f(x[i])`.
#[inline(always)]
fn map_body<T: Element, F: Fn(T) -> T>(x: &[T], out: &mut [T], f: F) {
    for (o, &x) in out.iter_mut().zip(x) {
        *o = f(x);
    }
}

/// `out[i] = g[i] · f(x[i])`.
#[inline(always)]
fn mul_map_body<T: Element, F: Fn(T) -> T>(g: &[T], x: &[T], out: &mut [T], f: F) {
    for ((o, &g), &x) in out.iter_mut().zip(g).zip(x) {
        *o = g * f(x);
    }
}

/// `out[i] = f(a[i], b[i])`.
#[inline(always)]
fn zip_body<T: Element, F: Fn(T, T) -> T>(a: &[T], b: &[T], out: &mut [T], f: F) {
    for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
        *o = f(a, b);
    }
}

isa_dispatch! {
    fn map_isa<T: Element, F: Fn(T) -> T>(x: &[T], out: &mut [T], f: F) -> () = map_body;
}
isa_dispatch! {
    fn mul_map_isa<T: Element, F: Fn(T) -> T>(g: &[T], x: &[T], out: &mut [T], f: F) -> () = mul_map_body;
}
isa_dispatch! {
    fn zip_isa<T: Element, F: Fn(T, T) -> T>(a: &[T], b: &[T], out: &mut [T], f: F) -> () = zip_body;
}

fn map_par<T: Element, F: Fn(T) -> T + Sync + Send>(x: &[T], f: F) -> Vec<T> {
    let isa = Isa::best();
    let mut out = vec![T::zero(); x.len()];
    for_each_chunk(&mut out, PAR_CHUNK, x.len(), |i, o| {
        map_isa(isa, &x[i * PAR_CHUNK..][..o.len()], o, &f);
    });
    out
}

pub(crate) fn unary_kernel<T: Element>(op: UnaryOp, x: &[T]) -> Vec<T> {
    with_unary_fn!(op, T, f => map_par(x, f))
}

/// `g · op(x)` element by element, one loop per op.
pub(crate) fn mul_unary_kernel<T: Element>(g: &[T], x: &[T], op: UnaryOp) -> Vec<T> {
    with_unary_fn!(op, T, f => mul_map_par(g, x, f))
}

fn mul_map_par<T: Element, F: Fn(T) -> T + Sync + Send>(g: &[T], x: &[T], f: F) -> Vec<T> {
    let isa = Isa::best();
    zip_chunks(g, x, |o, g, x| mul_map_isa(isa, g, x, o, &f))
}

/// A new buffer of `a`'s length filled by `run(out, a, b)` over matching
/// chunks of the three, in parallel where the buffers are large.
fn zip_chunks<T: Element>(
    a: &[T],
    b: &[T],
    run: impl Fn(&mut [T], &[T], &[T]) + Sync + Send,
) -> Vec<T> {
    let mut out = vec![T::zero(); a.len()];
    for_each_chunk(&mut out, PAR_CHUNK, a.len(), |i, o| {
        let at = i * PAR_CHUNK..i * PAR_CHUNK + o.len();
        run(o, &a[at.clone()], &b[at]);
    });
    out
}

/// Evaluate `$body` with `$f` bound to `binary_scalar` for the constant
/// `$op`: one closure type per op, so the loops of `$body` are compiled per
/// op with the match folded away.
macro_rules! with_binary_fn {
    ($op:expr, $T:ty, $f:ident => $body:expr) => {{
        macro_rules! arm {
            ($variant:ident) => {{
                let $f = move |x: $T, y: $T| binary_scalar(BinaryOp::$variant, x, y);
                $body
            }};
        }
        match $op {
            BinaryOp::Add => arm!(Add),
            BinaryOp::Sub => arm!(Sub),
            BinaryOp::Mul => arm!(Mul),
            BinaryOp::Div => arm!(Div),
            BinaryOp::Maximum => arm!(Maximum),
            BinaryOp::Minimum => arm!(Minimum),
            BinaryOp::Eq => arm!(Eq),
            BinaryOp::Ne => arm!(Ne),
            BinaryOp::Lt => arm!(Lt),
            BinaryOp::Le => arm!(Le),
            BinaryOp::Gt => arm!(Gt),
            BinaryOp::Ge => arm!(Ge),
        }
    }};
}

pub(crate) fn same_shape_kernel<T: Element>(op: BinaryOp, a: &[T], b: &[T]) -> Vec<T> {
    let isa = Isa::best();
    with_binary_fn!(op, T, f => zip_chunks(a, b, |o, a, b| zip_isa(isa, a, b, o, f)))
}

/// General broadcasting, for shapes that differ.
pub(crate) fn broadcast_kernel<T: Element>(
    op: BinaryOp,
    a: &[T],
    ashape: &[usize],
    b: &[T],
    bshape: &[usize],
    out_shape: &[usize],
) -> Vec<T> {
    with_binary_fn!(op, T, f => broadcast_rows(f, a, ashape, b, bshape, out_shape))
}

/// One row of the last output dim at a time; within a row each operand is
/// contiguous (stride 1) or one repeated value (stride 0), and those cases
/// are plain slice loops, which vectorise.
fn broadcast_rows<T: Element, F: Fn(T, T) -> T + Sync + Send>(
    f: F,
    a: &[T],
    ashape: &[usize],
    b: &[T],
    bshape: &[usize],
    out_shape: &[usize],
) -> Vec<T> {
    let n = out_shape.iter().product::<usize>();
    let mut out = vec![T::zero(); n];
    if n == 0 {
        return out;
    }
    let nd = out_shape.len();
    let last = out_shape[nd - 1];
    let sa = broadcast_strides(ashape, out_shape);
    let sb = broadcast_strides(bshape, out_shape);
    let (la, lb) = (sa[nd - 1], sb[nd - 1]);
    let row = |r: usize, o: &mut [T]| {
        // Offsets of this row's first element in a and b.
        let (mut oa, mut ob, mut rem) = (0, 0, r);
        for d in (0..nd - 1).rev() {
            let i = rem % out_shape[d];
            rem /= out_shape[d];
            oa += i * sa[d];
            ob += i * sb[d];
        }
        let len = o.len();
        match (la, lb) {
            (1, 1) => {
                for ((o, &x), &y) in o.iter_mut().zip(&a[oa..oa + len]).zip(&b[ob..ob + len]) {
                    *o = f(x, y);
                }
            }
            (1, 0) => {
                let y = b[ob];
                for (o, &x) in o.iter_mut().zip(&a[oa..oa + len]) {
                    *o = f(x, y);
                }
            }
            (0, 1) => {
                let x = a[oa];
                for (o, &y) in o.iter_mut().zip(&b[ob..ob + len]) {
                    *o = f(x, y);
                }
            }
            _ => {
                for (j, o) in o.iter_mut().enumerate() {
                    *o = f(a[oa + j * la], b[ob + j * lb]);
                }
            }
        }
    };
    for_each_chunk(&mut out, last, n, row);
    out
}

pub(crate) fn where_kernel<T: Element>(
    c: &[T],
    a: &[T],
    b: &[T],
    shapes: [&[usize]; 3],
    out_shape: &[usize],
) -> Vec<T> {
    let n = out_shape.iter().product::<usize>();
    let nd = out_shape.len();
    let st: Vec<Vec<usize>> = shapes
        .iter()
        .map(|s| broadcast_strides(s, out_shape))
        .collect();
    let mut idx = vec![0usize; nd];
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let off = |s: &Vec<usize>| idx.iter().zip(s).map(|(i, s)| i * s).sum::<usize>();
        out.push(if c[off(&st[0])] != T::zero() {
            a[off(&st[1])]
        } else {
            b[off(&st[2])]
        });
        for d in (0..nd).rev() {
            idx[d] += 1;
            if idx[d] < out_shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

// After the macros, which it uses.
#[cfg(test)]
#[path = "isa_tests.rs"]
mod isa_tests;

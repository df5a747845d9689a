//! Element-wise operations with NumPy broadcasting.

use rayon::prelude::*;

use crate::dtype::Element;
use crate::shape::{broadcast_shapes, broadcast_strides};
use crate::simd::SimdElement;
use crate::storage::Storage;
use crate::tensor::Tensor;

/// Element count above which loops are split across rayon's threads.
pub(crate) const PAR_THRESHOLD: usize = 1 << 15;
/// Elements per parallel chunk.
pub(crate) const PAR_CHUNK: usize = 1 << 14;

#[derive(Copy, Clone, Debug, PartialEq)]
pub enum UnaryOp {
    Neg,
    Exp,
    Log,
    Abs,
    Sqrt,
    Recip,
    Square,
    /// Sign: -1, 0 or 1.
    Sign,
    Powf(f64),
    Clamp(f64, f64),
    /// `x * scale + shift`.
    Affine(f64, f64),
    LeakyRelu(f64),
    /// Derivative of leaky ReLU: 1 where x > 0, else the slope.
    LeakyReluGrad(f64),
    /// 1 where `lo <= x <= hi`, else 0 (the derivative mask of clamp).
    InRange(f64, f64),
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    Add,
    Sub,
    Mul,
    Div,
    Maximum,
    Minimum,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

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

fn map_par<T: Element, F: Fn(T) -> T + Sync + Send>(x: &[T], f: F) -> Vec<T> {
    if x.len() >= PAR_THRESHOLD {
        let mut out = vec![T::zero(); x.len()];
        out.par_chunks_mut(PAR_CHUNK)
            .zip(x.par_chunks(PAR_CHUNK))
            .for_each(|(o, i)| o.iter_mut().zip(i).for_each(|(o, &i)| *o = f(i)));
        out
    } else {
        x.iter().map(|&v| f(v)).collect()
    }
}

fn unary_kernel<T: Element>(op: UnaryOp, x: &[T]) -> Vec<T> {
    with_unary_fn!(op, T, f => map_par(x, f))
}

/// `g · op(x)` element by element, one loop per op.
fn mul_unary_kernel<T: Element>(g: &[T], x: &[T], op: UnaryOp) -> Vec<T> {
    with_unary_fn!(op, T, f => mul_map_par(g, x, f))
}

fn mul_map_par<T: Element, F: Fn(T) -> T + Sync + Send>(g: &[T], x: &[T], f: F) -> Vec<T> {
    zip_chunks(g, x, |o, g, x| {
        for ((o, &g), &x) in o.iter_mut().zip(g).zip(x) {
            *o = g * f(x);
        }
    })
}

fn same_shape_kernel<T: Element + SimdElement>(op: BinaryOp, a: &[T], b: &[T]) -> Vec<T> {
    zip_chunks(a, b, |o, a, b| {
        if !T::simd_binary(op, a, b, o) {
            for i in 0..o.len() {
                o[i] = binary_scalar(op, a[i], b[i]);
            }
        }
    })
}

/// A new buffer of `a`'s length filled by `run(out, a, b)` over matching
/// chunks of the three, in parallel where the buffers are large.
fn zip_chunks<T: Element>(
    a: &[T],
    b: &[T],
    run: impl Fn(&mut [T], &[T], &[T]) + Sync + Send,
) -> Vec<T> {
    let mut out = vec![T::zero(); a.len()];
    if a.len() >= PAR_THRESHOLD {
        out.par_chunks_mut(PAR_CHUNK)
            .zip(a.par_chunks(PAR_CHUNK).zip(b.par_chunks(PAR_CHUNK)))
            .for_each(|(o, (a, b))| run(o, a, b));
    } else {
        run(&mut out, a, b);
    }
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

/// General broadcasting, for shapes that differ.
fn broadcast_kernel<T: Element>(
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
    if n >= PAR_THRESHOLD {
        out.par_chunks_mut(last)
            .enumerate()
            .for_each(|(r, o)| row(r, o));
    } else {
        out.chunks_mut(last)
            .enumerate()
            .for_each(|(r, o)| row(r, o));
    }
    out
}

fn where_kernel<T: Element>(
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

fn check_same_dtype(op: &str, a: &Tensor, b: &Tensor) {
    assert_eq!(
        a.dtype(),
        b.dtype(),
        "{op}: element types differ ({} vs {})",
        a.dtype(),
        b.dtype()
    );
    assert_eq!(
        a.device(),
        b.device(),
        "{op}: tensors on different devices ({} vs {})",
        a.device(),
        b.device()
    );
}

impl Tensor {
    pub fn unary(&self, op: UnaryOp) -> Tensor {
        match self.storage() {
            Storage::Cpu(s) => Tensor::from_cpu(
                crate::map_cpu!(s, |v: T| unary_kernel::<T>(op, v)),
                self.shape().to_vec(),
            ),
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => Tensor::from_cuda(
                crate::cuda::elementwise::unary(s, op),
                self.shape().to_vec(),
            ),
        }
    }

    pub fn binary(&self, other: &Tensor, op: BinaryOp) -> Tensor {
        check_same_dtype(&format!("{op:?}"), self, other);
        let out_shape = broadcast_shapes(self.shape(), other.shape(), &format!("{op:?}"));
        #[cfg(feature = "cuda")]
        if let (Some(a), Some(b)) = (self.cuda_storage(), other.cuda_storage()) {
            let y =
                crate::cuda::elementwise::binary(a, self.shape(), b, other.shape(), &out_shape, op);
            return Tensor::from_cuda(y, out_shape);
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => {
            let (a, b) = (self.as_slice::<T>(), other.as_slice::<T>());
            let v = if self.shape() == other.shape() {
                same_shape_kernel(op, a, b)
            } else {
                broadcast_kernel(op, a, self.shape(), b, other.shape(), &out_shape)
            };
            T::into_storage(v)
        });
        Tensor::from_cpu(data, out_shape)
    }

    /// `self · op(x)` in one pass (the backward of an element-wise op:
    /// `g · f'(x)`), without the intermediate `op(x)` where the shapes
    /// match; broadcast as `mul` otherwise.
    pub fn mul_unary(&self, x: &Tensor, op: UnaryOp) -> Tensor {
        check_same_dtype("mul_unary", self, x);
        if self.shape() != x.shape() {
            return self.mul(&x.unary(op));
        }
        #[cfg(feature = "cuda")]
        if let (Some(g), Some(xs)) = (self.cuda_storage(), x.cuda_storage()) {
            return Tensor::from_cuda(
                crate::cuda::elementwise::mul_unary(g, xs, op),
                self.shape().to_vec(),
            );
        }
        let data = crate::dispatch_dtype!(self.dtype(), T => T::into_storage(
            mul_unary_kernel(self.as_slice::<T>(), x.as_slice::<T>(), op)
        ));
        Tensor::from_cpu(data, self.shape().to_vec())
    }

    /// `cond != 0 ? self : other`, broadcasting all three.
    pub fn where_cond(cond: &Tensor, a: &Tensor, b: &Tensor) -> Tensor {
        check_same_dtype("where", a, b);
        check_same_dtype("where", cond, a);
        let s = broadcast_shapes(cond.shape(), a.shape(), "where");
        let s = broadcast_shapes(&s, b.shape(), "where");
        #[cfg(feature = "cuda")]
        if let (Some(cs), Some(xa), Some(xb)) =
            (cond.cuda_storage(), a.cuda_storage(), b.cuda_storage())
        {
            let shapes = [cond.shape(), a.shape(), b.shape()];
            return Tensor::from_cuda(
                crate::cuda::elementwise::where_cond(cs, xa, xb, shapes, &s),
                s,
            );
        }
        let data = crate::dispatch_dtype!(a.dtype(), T => T::into_storage(where_kernel(
            cond.as_slice::<T>(),
            a.as_slice::<T>(),
            b.as_slice::<T>(),
            [cond.shape(), a.shape(), b.shape()],
            &s,
        )));
        Tensor::from_cpu(data, s)
    }

    pub fn add(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Add)
    }
    pub fn sub(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Sub)
    }
    pub fn mul(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Mul)
    }
    pub fn div(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Div)
    }
    pub fn maximum(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Maximum)
    }
    pub fn minimum(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Minimum)
    }
    pub fn eq_mask(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Eq)
    }
    pub fn ne_mask(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Ne)
    }
    pub fn lt(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Lt)
    }
    pub fn le(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Le)
    }
    pub fn gt(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Gt)
    }
    pub fn ge(&self, o: &Tensor) -> Tensor {
        self.binary(o, BinaryOp::Ge)
    }
    pub fn neg(&self) -> Tensor {
        self.unary(UnaryOp::Neg)
    }
    pub fn exp(&self) -> Tensor {
        self.unary(UnaryOp::Exp)
    }
    pub fn log(&self) -> Tensor {
        self.unary(UnaryOp::Log)
    }
    pub fn abs(&self) -> Tensor {
        self.unary(UnaryOp::Abs)
    }
    pub fn sqrt(&self) -> Tensor {
        self.unary(UnaryOp::Sqrt)
    }
    pub fn recip(&self) -> Tensor {
        self.unary(UnaryOp::Recip)
    }
    pub fn square(&self) -> Tensor {
        self.unary(UnaryOp::Square)
    }
    pub fn sign(&self) -> Tensor {
        self.unary(UnaryOp::Sign)
    }
    pub fn powf(&self, p: f64) -> Tensor {
        self.unary(UnaryOp::Powf(p))
    }
    pub fn clamp(&self, lo: f64, hi: f64) -> Tensor {
        self.unary(UnaryOp::Clamp(lo, hi))
    }
    /// `self * scale + shift`.
    pub fn affine(&self, scale: f64, shift: f64) -> Tensor {
        self.unary(UnaryOp::Affine(scale, shift))
    }
    pub fn add_scalar(&self, v: f64) -> Tensor {
        self.affine(1.0, v)
    }
    pub fn mul_scalar(&self, v: f64) -> Tensor {
        self.affine(v, 0.0)
    }
    pub fn leaky_relu(&self, slope: f64) -> Tensor {
        self.unary(UnaryOp::LeakyRelu(slope))
    }
}

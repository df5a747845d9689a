//! Element-wise kernels on the GPU: unary maps, broadcasting binary ops,
//! `where`, fills and element-type conversion.

use std::sync::Arc;

use crate::cuda::{grid_1d, CudaDevice, CudaStorage, KernelSource, Launch};
use crate::descriptors::{BinaryOp, UnaryOp};
use crate::dtype::DType;
use crate::shape::broadcast_strides;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "elementwise",
    code: include_str!("elementwise.cu"),
};

const MAX_DIMS: usize = 8;

/// Mirror of the kernels' `Broadcast` struct.
#[repr(C)]
#[derive(Copy, Clone)]
pub(crate) struct Broadcast {
    shape: [i64; MAX_DIMS],
    stride: [[i64; MAX_DIMS]; 3],
    ndim: i32,
}

impl Broadcast {
    /// Strides of up to three inputs broadcast to `out`.
    pub(crate) fn new(inputs: &[&[usize]], out: &[usize]) -> Broadcast {
        assert!(
            out.len() <= MAX_DIMS,
            "cuda: broadcasting supports at most {MAX_DIMS} dimensions, got {out:?}"
        );
        let mut b = Broadcast {
            shape: [1; MAX_DIMS],
            stride: [[0; MAX_DIMS]; 3],
            ndim: out.len() as i32,
        };
        for (d, &s) in out.iter().enumerate() {
            b.shape[d] = s as i64;
        }
        for (k, shape) in inputs.iter().enumerate() {
            for (d, s) in broadcast_strides(shape, out).into_iter().enumerate() {
                b.stride[k][d] = s as i64;
            }
        }
        b
    }
}

fn unary_code(op: UnaryOp) -> (i32, f64, f64) {
    match op {
        UnaryOp::Neg => (0, 0.0, 0.0),
        UnaryOp::Exp => (1, 0.0, 0.0),
        UnaryOp::Log => (2, 0.0, 0.0),
        UnaryOp::Abs => (3, 0.0, 0.0),
        UnaryOp::Sqrt => (4, 0.0, 0.0),
        UnaryOp::Recip => (5, 0.0, 0.0),
        UnaryOp::Square => (6, 0.0, 0.0),
        UnaryOp::Sign => (7, 0.0, 0.0),
        UnaryOp::Powf(p) => (8, p, 0.0),
        UnaryOp::Clamp(lo, hi) => (9, lo, hi),
        UnaryOp::Affine(a, b) => (10, a, b),
        UnaryOp::LeakyRelu(s) => (11, s, 0.0),
        UnaryOp::LeakyReluGrad(s) => (12, s, 0.0),
        UnaryOp::InRange(lo, hi) => (13, lo, hi),
    }
}

fn binary_code(op: BinaryOp) -> i32 {
    match op {
        BinaryOp::Add => 0,
        BinaryOp::Sub => 1,
        BinaryOp::Mul => 2,
        BinaryOp::Div => 3,
        BinaryOp::Maximum => 4,
        BinaryOp::Minimum => 5,
        BinaryOp::Eq => 6,
        BinaryOp::Ne => 7,
        BinaryOp::Lt => 8,
        BinaryOp::Le => 9,
        BinaryOp::Gt => 10,
        BinaryOp::Ge => 11,
    }
}

pub(crate) fn unary(x: &CudaStorage, op: UnaryOp) -> CudaStorage {
    unary_kernel("unary", &[x], op)
}

/// `g · op(x)` for buffers of one length.
pub(crate) fn mul_unary(g: &CudaStorage, x: &CudaStorage, op: UnaryOp) -> CudaStorage {
    unary_kernel("mul_unary", &[g, x], op)
}

/// Launch `kernel(inputs.., y, n, op, a, b)` over a new `y` of the first
/// input's length.
fn unary_kernel(kernel: &str, inputs: &[&CudaStorage], op: UnaryOp) -> CudaStorage {
    let first = inputs[0];
    let (dev, n) = (first.device(), first.len());
    let y = CudaStorage::alloc(dev, first.dtype(), n);
    let (code, a, b) = unary_code(op);
    let launch = inputs
        .iter()
        .fold(Launch::new(dev, &SOURCE, first.dtype(), kernel), |l, s| {
            l.buf(s)
        });
    launch
        .buf(&y)
        .int(n as i64)
        .i32(code)
        .scalar(a)
        .scalar(b)
        .run(grid_1d(n));
    y
}

pub(crate) fn binary(
    a: &CudaStorage,
    ashape: &[usize],
    b: &CudaStorage,
    bshape: &[usize],
    out: &[usize],
    op: BinaryOp,
) -> CudaStorage {
    let dev = a.device();
    let n: usize = out.iter().product();
    let y = CudaStorage::alloc(dev, a.dtype(), n);
    let launch = if ashape == bshape {
        Launch::new(dev, &SOURCE, a.dtype(), "binary_same")
            .buf(a)
            .buf(b)
            .buf(&y)
            .int(n as i64)
            .i32(binary_code(op))
    } else {
        Launch::new(dev, &SOURCE, a.dtype(), "binary_broadcast")
            .buf(a)
            .buf(b)
            .buf(&y)
            .int(n as i64)
            .i32(binary_code(op))
            .pod(&Broadcast::new(&[ashape, bshape], out))
    };
    launch.run(grid_1d(n));
    y
}

pub(crate) fn where_cond(
    c: &CudaStorage,
    a: &CudaStorage,
    b: &CudaStorage,
    shapes: [&[usize]; 3],
    out: &[usize],
) -> CudaStorage {
    let dev = a.device();
    let n: usize = out.iter().product();
    let y = CudaStorage::alloc(dev, a.dtype(), n);
    Launch::new(dev, &SOURCE, a.dtype(), "where_cond")
        .buf(c)
        .buf(a)
        .buf(b)
        .buf(&y)
        .int(n as i64)
        .pod(&Broadcast::new(&shapes, out))
        .run(grid_1d(n));
    y
}

/// `len` copies of `value`.
pub(crate) fn full(dev: &Arc<CudaDevice>, dtype: DType, len: usize, value: f64) -> CudaStorage {
    if value == 0.0 {
        return CudaStorage::zeros(dev, dtype, len);
    }
    let y = CudaStorage::alloc(dev, dtype, len);
    Launch::new(dev, &SOURCE, dtype, "fill")
        .buf(&y)
        .int(len as i64)
        .scalar(value)
        .run(grid_1d(len));
    y
}

/// The values converted to `dtype`.
pub(crate) fn cast(x: &CudaStorage, dtype: DType) -> CudaStorage {
    let dev = x.device();
    let n = x.len();
    let y = CudaStorage::alloc(dev, dtype, n);
    let name = match dtype {
        DType::F32 => "to_f32",
        DType::F64 => "to_f64",
    };
    Launch::new(dev, &SOURCE, x.dtype(), name)
        .buf(x)
        .buf(&y)
        .int(n as i64)
        .run(grid_1d(n));
    y
}

//! Element-wise operations with NumPy broadcasting: unary maps, binary
//! arithmetic and comparisons, `g · f'(x)` for backward rules, `where`.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::descriptors::{BinaryOp, UnaryOp};
use crate::dtype::Element;
use crate::ops::dispatch::{operands, same_dtype_and_device, Operands};
use crate::shape::broadcast_shapes;
use crate::tensor::Tensor;

impl Tensor {
    pub fn unary(&self, op: UnaryOp) -> Tensor {
        let shape = self.shape().to_vec();
        match operands("unary", [self]) {
            Operands::Cpu([x]) => {
                let data = crate::dispatch_dtype!(x.dtype(), T => T::into_storage(
                    cpu::unary_kernel::<T>(op, x.as_slice::<T>())
                ));
                Tensor::from_cpu(data, shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x]) => Tensor::from_cuda(cuda::unary(x, op), shape),
        }
    }

    pub fn binary(&self, other: &Tensor, op: BinaryOp) -> Tensor {
        same_dtype_and_device(&format!("{op:?}"), self, other);
        let out_shape = broadcast_shapes(self.shape(), other.shape(), &format!("{op:?}"));
        match operands("binary", [self, other]) {
            Operands::Cpu([a, b]) => {
                let data = crate::dispatch_dtype!(a.dtype(), T => {
                    let (xa, xb) = (a.as_slice::<T>(), b.as_slice::<T>());
                    let v = if a.shape() == b.shape() {
                        cpu::same_shape_kernel(op, xa, xb)
                    } else {
                        cpu::broadcast_kernel(op, xa, a.shape(), xb, b.shape(), &out_shape)
                    };
                    T::into_storage(v)
                });
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([a, b]) => {
                let y = cuda::binary(a, self.shape(), b, other.shape(), &out_shape, op);
                Tensor::from_cuda(y, out_shape)
            }
        }
    }

    /// `self · op(x)` in one pass (the backward of an element-wise op:
    /// `g · f'(x)`), without the intermediate `op(x)` where the shapes
    /// match; broadcast as `mul` otherwise.
    pub fn mul_unary(&self, x: &Tensor, op: UnaryOp) -> Tensor {
        same_dtype_and_device("mul_unary", self, x);
        if self.shape() != x.shape() {
            return self.mul(&x.unary(op));
        }
        let shape = self.shape().to_vec();
        match operands("mul_unary", [self, x]) {
            Operands::Cpu([g, x]) => {
                let data = crate::dispatch_dtype!(g.dtype(), T => T::into_storage(
                    cpu::mul_unary_kernel(g.as_slice::<T>(), x.as_slice::<T>(), op)
                ));
                Tensor::from_cpu(data, shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([g, x]) => Tensor::from_cuda(cuda::mul_unary(g, x, op), shape),
        }
    }

    /// `cond != 0 ? self : other`, broadcasting all three.
    pub fn where_cond(cond: &Tensor, a: &Tensor, b: &Tensor) -> Tensor {
        same_dtype_and_device("where", a, b);
        same_dtype_and_device("where", cond, a);
        let s = broadcast_shapes(cond.shape(), a.shape(), "where");
        let s = broadcast_shapes(&s, b.shape(), "where");
        let shapes = [cond.shape(), a.shape(), b.shape()];
        match operands("where", [cond, a, b]) {
            Operands::Cpu([c, a, b]) => {
                let data = crate::dispatch_dtype!(a.dtype(), T => T::into_storage(cpu::where_kernel(
                    c.as_slice::<T>(),
                    a.as_slice::<T>(),
                    b.as_slice::<T>(),
                    shapes,
                    &s,
                )));
                Tensor::from_cpu(data, s)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([c, a, b]) => {
                Tensor::from_cuda(cuda::where_cond(c, a, b, shapes, &s), s)
            }
        }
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

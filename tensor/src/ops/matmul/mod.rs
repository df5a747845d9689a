//! Matrix products over the last two dimensions with broadcast batches:
//! faer on the host, cuBLAS on the GPU (the one family without CUDA C of
//! its own).

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

pub use cpu::gemm;

use crate::dtype::Element;
use crate::ops::dispatch::{operands, same_dtype_and_device, Operands};
use crate::tensor::Tensor;

impl Tensor {
    /// Matrix product over the last two dimensions, batch dimensions
    /// broadcast (NumPy's `matmul`; 1-D operands are not promoted).
    pub fn matmul(&self, other: &Tensor) -> Tensor {
        self.matmul_t(other, false, false)
    }

    /// `matmul` with either operand's last two dimensions transposed,
    /// without copying it.
    pub fn matmul_t(&self, other: &Tensor, ta: bool, tb: bool) -> Tensor {
        let (a, b) = (self, other);
        assert!(
            a.ndim() >= 2 && b.ndim() >= 2,
            "matmul: operands need at least 2 dimensions, got {:?} and {:?}",
            a.shape(),
            b.shape()
        );
        same_dtype_and_device("matmul", a, b);
        let (ar, ac) = (a.shape()[a.ndim() - 2], a.shape()[a.ndim() - 1]);
        let (br, bc) = (b.shape()[b.ndim() - 2], b.shape()[b.ndim() - 1]);
        let (m, k) = if ta { (ac, ar) } else { (ar, ac) };
        let (k2, n) = if tb { (bc, br) } else { (br, bc) };
        assert_eq!(
            k,
            k2,
            "matmul: inner dimensions differ for {:?}{} and {:?}{}",
            a.shape(),
            if ta { "ᵀ" } else { "" },
            b.shape(),
            if tb { "ᵀ" } else { "" }
        );
        let abatch = &a.shape()[..a.ndim() - 2];
        let bbatch = &b.shape()[..b.ndim() - 2];
        let batch_shape = crate::shape::broadcast_shapes(abatch, bbatch, "matmul");
        let nb: usize = batch_shape.iter().product();
        // A batch that neither matches nor is 1 (e.g. [2, 1] against [3])
        // is broadcast out to the full batch first.
        let expand = |t: &Tensor, tbatch: &[usize]| -> Tensor {
            let p: usize = tbatch.iter().product();
            if p == nb || p == 1 {
                t.clone()
            } else {
                let mut s = batch_shape.clone();
                s.extend_from_slice(&t.shape()[t.ndim() - 2..]);
                t.broadcast_to(&s)
            }
        };
        let (a, b) = (&expand(a, abatch), &expand(b, bbatch));
        let a_full = a.numel() == nb * m * k && nb > 1;
        let b_full = b.numel() == nb * k * n && nb > 1;
        let mut out_shape = batch_shape.clone();
        out_shape.extend([m, n]);
        match operands("matmul", [a, b]) {
            Operands::Cpu([a, b]) => {
                let data = crate::dispatch_dtype!(a.dtype(), T => T::into_storage(cpu::batched(
                    a.as_slice::<T>(),
                    b.as_slice::<T>(),
                    (m, n, k),
                    (ta, tb),
                    nb,
                    (a_full, b_full),
                )));
                Tensor::from_cpu(data, out_shape)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([sa, sb]) => {
                let g = cuda::Gemm {
                    m,
                    n,
                    k,
                    ta,
                    tb,
                    batch: nb,
                    a_batched: a_full,
                    b_batched: b_full,
                };
                Tensor::from_cuda(cuda::matmul(sa, sb, g), out_shape)
            }
        }
    }
}

//! The one dispatch of every op: where its tensor operands live.
//!
//! An op's public method checks shapes, then matches on `operands(..)`:
//! `Operands::Cpu` hands the host tensors to its `cpu.rs` kernel,
//! `Operands::Cuda` their GPU buffers to its `cuda.rs` kernel. With the
//! `cuda` feature the compiler requires both arms, so an op without a GPU
//! kernel is a build error, not a panic at run time.

#[cfg(feature = "cuda")]
use crate::cuda::CudaStorage;
use crate::tensor::Tensor;

/// An op's operands: all on the host, or the buffers of all on one GPU.
pub(crate) enum Operands<'a, const K: usize> {
    Cpu([&'a Tensor; K]),
    #[cfg(feature = "cuda")]
    Cuda([&'a CudaStorage; K]),
}

/// Where the operands of `op` live. Operands on different devices panic
/// naming the op and the devices, as a shape mismatch does.
pub(crate) fn operands<'a, const K: usize>(op: &str, tensors: [&'a Tensor; K]) -> Operands<'a, K> {
    same_device(op, &tensors);
    #[cfg(feature = "cuda")]
    if tensors[0].cuda_storage().is_some() {
        return Operands::Cuda(tensors.map(|t| t.cuda_storage().expect("checked: one device")));
    }
    Operands::Cpu(tensors)
}

/// Panics (naming `op`) unless every tensor lives on the first one's device.
pub(crate) fn same_device(op: &str, tensors: &[&Tensor]) {
    let first = tensors[0].device();
    for t in &tensors[1..] {
        assert!(
            t.device() == first,
            "{op}: tensors on different devices ({first} vs {})",
            t.device()
        );
    }
}

/// Panics (naming `op`) unless both tensors share element type and device.
pub(crate) fn same_dtype_and_device(op: &str, a: &Tensor, b: &Tensor) {
    assert_eq!(
        a.dtype(),
        b.dtype(),
        "{op}: element types differ ({} vs {})",
        a.dtype(),
        b.dtype()
    );
    same_device(op, &[a, b]);
}

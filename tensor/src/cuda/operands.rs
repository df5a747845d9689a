//! Device checks shared by the ops with several tensor operands.

use super::CudaStorage;
use crate::tensor::Tensor;

/// The GPU buffers of an op's operands when all of them live on one GPU,
/// `None` when all live on the host. Operands on different devices panic
/// naming the op and the devices, as a shape mismatch does.
pub(crate) fn on_gpu<'a, const K: usize>(
    op: &str,
    operands: [&'a Tensor; K],
) -> Option<[&'a CudaStorage; K]> {
    let first = operands[0].device();
    for t in &operands[1..] {
        assert!(
            t.device() == first,
            "{op}: tensors on different devices ({first} vs {})",
            t.device()
        );
    }
    operands[0].cuda_storage()?;
    Some(operands.map(|t| t.cuda_storage().expect("checked: same device")))
}

//! The Adam update of one parameter (PyTorch's `_single_tensor_adam`, no
//! weight decay, no amsgrad), in the parameter's element type:
//! m ← m + (1 − β₁)(g − m); v ← β₂v + (1 − β₂)g²;
//! p ← p − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε).

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::descriptors::AdamScalars;
use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

/// One Adam step of parameter `p` with gradient `g` at step `t` (from 1):
/// updates the moments `m` and `v` in place and returns the new parameter.
/// All four tensors share shape, element type and device.
#[allow(clippy::too_many_arguments)]
pub fn adam_update(
    p: &Tensor,
    g: &Tensor,
    m: &mut Tensor,
    v: &mut Tensor,
    t: u64,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
) -> Tensor {
    for (what, x) in [
        ("gradient", g),
        ("first moment", &*m),
        ("second moment", &*v),
    ] {
        assert!(
            x.shape() == p.shape() && x.dtype() == p.dtype() && x.device() == p.device(),
            "adam_update: {what} {:?} ({}, {}) does not match the parameter {:?} ({}, {})",
            x.shape(),
            x.dtype(),
            x.device(),
            p.shape(),
            p.dtype(),
            p.device()
        );
    }
    let k = AdamScalars::new(t, lr, beta1, beta2, eps);
    match operands("adam_update", [p, g]) {
        Operands::Cpu([p, g]) => {
            crate::dispatch_dtype!(p.dtype(), T => cpu::adam::<T>(p, g, m, v, &k))
        }
        #[cfg(feature = "cuda")]
        Operands::Cuda([ps, gs]) => {
            // The moments are written in place (checked above: same device).
            let ms = m.cuda_storage_mut().expect("checked: one device");
            let vs = v.cuda_storage_mut().expect("checked: one device");
            Tensor::from_cuda(cuda::adam(ps, gs, ms, vs, &k), p.shape().to_vec())
        }
    }
}

//! The Adam update of one parameter (PyTorch's `_single_tensor_adam`, no
//! weight decay, no amsgrad), in the parameter's element type:
//! m ← m + (1 − β₁)(g − m); v ← β₂v + (1 − β₂)g²;
//! p ← p − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε).

use crate::dtype::Element;
use crate::tensor::Tensor;

/// The step's constants, computed in double precision as PyTorch does;
/// kernels round them to the element type.
pub(crate) struct AdamScalars {
    pub one_m_b1: f64,
    pub b2: f64,
    pub one_m_b2: f64,
    pub neg_step_size: f64,
    pub bias2_sqrt: f64,
    pub eps: f64,
}

impl AdamScalars {
    fn new(t: u64, lr: f64, beta1: f64, beta2: f64, eps: f64) -> AdamScalars {
        let bias1 = 1.0 - beta1.powi(t as i32);
        AdamScalars {
            one_m_b1: 1.0 - beta1,
            b2: beta2,
            one_m_b2: 1.0 - beta2,
            neg_step_size: -lr / bias1,
            bias2_sqrt: (1.0 - beta2.powi(t as i32)).sqrt(),
            eps,
        }
    }
}

fn adam_cpu<T: Element>(
    p: &Tensor,
    g: &Tensor,
    m: &mut Tensor,
    v: &mut Tensor,
    k: &AdamScalars,
) -> Tensor {
    let c = T::from_f64_lossy;
    let (one_m_b1, b2, one_m_b2) = (c(k.one_m_b1), c(k.b2), c(k.one_m_b2));
    let (neg_step_size, bias2_sqrt, eps) = (c(k.neg_step_size), c(k.bias2_sqrt), c(k.eps));
    let g = g.as_slice::<T>();
    let mut out = p.as_slice::<T>().to_vec();
    let ms = m.make_mut::<T>();
    for (mi, &gi) in ms.iter_mut().zip(g) {
        // lerp with weight < 0.5: m + w·(g − m)
        *mi += one_m_b1 * (gi - *mi);
    }
    let vs = v.make_mut::<T>();
    for (vi, &gi) in vs.iter_mut().zip(g) {
        *vi = *vi * b2 + one_m_b2 * gi * gi;
    }
    let (ms, vs) = (m.as_slice::<T>(), v.as_slice::<T>());
    for ((pi, &mi), &vi) in out.iter_mut().zip(ms).zip(vs) {
        let denom = vi.sqrt() / bias2_sqrt + eps;
        // addcdiv: p + value · m / denom, evaluated left to right
        *pi += neg_step_size * mi / denom;
    }
    Tensor::from_vec(out, p.shape())
}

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
    #[cfg(feature = "cuda")]
    if let (Some(ps), Some(gs)) = (p.cuda_storage(), g.cuda_storage()) {
        let ms = m.cuda_storage_mut().expect("same device");
        let vs = v.cuda_storage_mut().expect("same device");
        let out = crate::cuda::optim::adam(ps, gs, ms, vs, &k);
        return Tensor::from_cuda(out, p.shape().to_vec());
    }
    crate::dispatch_dtype!(p.dtype(), T => adam_cpu::<T>(p, g, m, v, &k))
}

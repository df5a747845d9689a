//! The Adam update on the host, in the parameter's element type.

use crate::descriptors::AdamScalars;
use crate::dtype::Element;
use crate::tensor::Tensor;

/// The new parameter; `m` and `v` are updated in place.
pub(crate) fn adam<T: Element>(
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

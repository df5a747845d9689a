//! The Adam update on the GPU: one fused kernel that updates both moments
//! in place and writes the new parameter.

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};
use crate::descriptors::AdamScalars;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "optim",
    code: include_str!("optim.cu"),
};

/// The new parameter; `m` and `v` are updated in place.
pub(crate) fn adam(
    p: &CudaStorage,
    g: &CudaStorage,
    m: &mut CudaStorage,
    v: &mut CudaStorage,
    c: &AdamScalars,
) -> CudaStorage {
    let dev = p.device();
    let n = p.len();
    let out = CudaStorage::alloc(dev, p.dtype(), n);
    Launch::new(dev, &SOURCE, p.dtype(), "adam")
        .buf(p)
        .buf(g)
        .buf(m)
        .buf(v)
        .buf(&out)
        .int(n as i64)
        .scalar(c.one_m_b1)
        .scalar(c.b2)
        .scalar(c.one_m_b2)
        .scalar(c.neg_step_size)
        .scalar(c.bias2_sqrt)
        .scalar(c.eps)
        .run(grid_1d(n));
    out
}

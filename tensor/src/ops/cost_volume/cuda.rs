//! The cost volume of SPEC §2 on the GPU (kernels in
//! `cost_volume.cu`).

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "cost_volume",
    code: include_str!("cost_volume.cu"),
};

/// `[n, f, h, w]` of the features.
type Dims = [usize; 4];

/// The volume `N×2F×L×H×W` of the view whose features are `own`.
pub(crate) fn cost_volume(
    own: &CudaStorage,
    other: &CudaStorage,
    dims: Dims,
    levels: usize,
    right_view: bool,
) -> CudaStorage {
    let dev = own.device();
    let [n, f, h, w] = dims;
    let len = n * 2 * f * levels * h * w;
    let out = CudaStorage::alloc(dev, own.dtype(), len);
    Launch::new(dev, &SOURCE, own.dtype(), "cost_volume_fwd")
        .buf(own)
        .buf(other)
        .buf(&out)
        .int(n as i64)
        .int(f as i64)
        .int(levels as i64)
        .int(h as i64)
        .int(w as i64)
        .i32(right_view as i32)
        .run(grid_1d(len));
    out
}

/// The gradients to the view's own and to the other view's features.
pub(crate) fn cost_volume_backward(
    g: &CudaStorage,
    dims: Dims,
    levels: usize,
    right_view: bool,
) -> (CudaStorage, CudaStorage) {
    let dev = g.device();
    let [n, f, h, w] = dims;
    let len = n * f * h * w;
    let own = CudaStorage::alloc(dev, g.dtype(), len);
    let other = CudaStorage::alloc(dev, g.dtype(), len);
    Launch::new(dev, &SOURCE, g.dtype(), "cost_volume_bwd")
        .buf(g)
        .buf(&own)
        .buf(&other)
        .int(n as i64)
        .int(f as i64)
        .int(levels as i64)
        .int(h as i64)
        .int(w as i64)
        .i32(right_view as i32)
        .run(grid_1d(len));
    (own, other)
}

//! The fused soft argmin over upsampled levels on the GPU (see
//! `mod.rs`).

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "soft_argmin",
    code: include_str!("soft_argmin.cu"),
};

/// Shared memory for the level taps of `d` disparities.
fn taps_bytes(x: &CudaStorage, d: usize) -> u32 {
    (d * (2 * x.dtype().size_in_bytes() + 4)) as u32
}

pub(crate) fn forward(
    x: &CudaStorage,
    shape: (usize, usize, usize, usize),
    d: usize,
) -> CudaStorage {
    let (n, levels, h, w) = shape;
    let dev = x.device();
    let pixels = n * h * w;
    let y = CudaStorage::alloc(dev, x.dtype(), pixels);
    let mut cfg = grid_1d(pixels);
    cfg.shared_mem_bytes = taps_bytes(x, d);
    Launch::new(dev, &SOURCE, x.dtype(), "soft_argmin_forward")
        .buf(x)
        .buf(&y)
        .int(pixels as i64)
        .int((h * w) as i64)
        .i32(levels as i32)
        .i32(d as i32)
        .run(cfg);
    y
}

pub(crate) fn backward(
    x: &CudaStorage,
    g: &CudaStorage,
    shape: (usize, usize, usize, usize),
    d: usize,
) -> CudaStorage {
    let (n, levels, h, w) = shape;
    let dev = x.device();
    let pixels = n * h * w;
    let gx = CudaStorage::alloc(dev, x.dtype(), x.len());
    let mut cfg = grid_1d(pixels);
    cfg.shared_mem_bytes = taps_bytes(x, d);
    Launch::new(dev, &SOURCE, x.dtype(), "soft_argmin_backward")
        .buf(x)
        .buf(g)
        .buf(&gx)
        .int(pixels as i64)
        .int((h * w) as i64)
        .i32(levels as i32)
        .i32(d as i32)
        .run(cfg);
    gx
}

//! The horizontal warp of SPEC §3 on the GPU (kernels in `warp.cu`).

use cudarc::driver::LaunchConfig;

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};
use crate::dtype::DType;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "warp",
    code: include_str!("warp.cu"),
};

/// Threads of the per-row reduction (`REACH_BLOCK` in the source).
const REACH_BLOCK: u32 = 256;

/// `[n, c, h, w]` of the image.
type Dims = [usize; 4];

pub(crate) fn warp(img: &CudaStorage, disp: &CudaStorage, dims: Dims, sign: f64) -> CudaStorage {
    let dev = img.device();
    let [_, c, h, w] = dims;
    let n = img.len();
    let out = CudaStorage::alloc(dev, img.dtype(), n);
    Launch::new(dev, &SOURCE, img.dtype(), "warp_fwd")
        .buf(img)
        .buf(disp)
        .buf(&out)
        .int(n as i64)
        .int(c as i64)
        .int(h as i64)
        .int(w as i64)
        .scalar(sign)
        .run(grid_1d(n));
    out
}

/// Gradient to the image from the output gradient `g`.
pub(crate) fn warp_backward_image(
    g: &CudaStorage,
    disp: &CudaStorage,
    dims: Dims,
    sign: f64,
) -> CudaStorage {
    let dev = g.device();
    let [n, c, h, w] = dims;
    let rows = n * h;
    let reach = CudaStorage::alloc(dev, DType::F64, rows);
    Launch::new(dev, &SOURCE, g.dtype(), "warp_reach")
        .buf(disp)
        .buf(&reach)
        .int(rows as i64)
        .int(w as i64)
        .scalar(sign)
        .run(LaunchConfig {
            grid_dim: (rows.clamp(1, 65535) as u32, 1, 1),
            block_dim: (REACH_BLOCK, 1, 1),
            shared_mem_bytes: 0,
        });
    let gi = CudaStorage::alloc(dev, g.dtype(), g.len());
    Launch::new(dev, &SOURCE, g.dtype(), "warp_bwd_image")
        .buf(g)
        .buf(disp)
        .buf(&reach)
        .buf(&gi)
        .int(n as i64)
        .int(c as i64)
        .int(h as i64)
        .int(w as i64)
        .scalar(sign)
        .run(grid_1d(rows * w));
    gi
}

/// Gradient to the disparity at image `img` from the output gradient `g`.
pub(crate) fn warp_backward_disp(
    img: &CudaStorage,
    disp: &CudaStorage,
    g: &CudaStorage,
    dims: Dims,
    sign: f64,
) -> CudaStorage {
    let dev = img.device();
    let [n, c, h, w] = dims;
    let gd = CudaStorage::alloc(dev, img.dtype(), disp.len());
    Launch::new(dev, &SOURCE, img.dtype(), "warp_bwd_disp")
        .buf(img)
        .buf(disp)
        .buf(g)
        .buf(&gd)
        .int(n as i64)
        .int(c as i64)
        .int(h as i64)
        .int(w as i64)
        .scalar(sign)
        .run(grid_1d(n * h * w));
    gd
}

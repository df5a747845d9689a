//! Batch normalisation on the GPU (kernels in `batch_norm.cu`).
//! Per-channel statistics stay on the device as f64 vectors `[C]`.

use cudarc::driver::LaunchConfig;

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};
use crate::dtype::DType;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "batch_norm",
    code: include_str!("batch_norm.cu"),
};

/// Threads per block (`BN_BLOCK` in the source).
const BLOCK: usize = 256;

/// `(N, C, S)`: batch, channels, values per plane.
pub(crate) type Layout = (usize, usize, usize);

/// Blocks per channel of the reductions: about eight values per thread,
/// no block without a position to read. Fixed by the shape, so the order
/// of the sums is too.
fn parts((n, _, s): Layout) -> usize {
    (n * s)
        .div_ceil(BLOCK * 8)
        .clamp(1, s.div_ceil(BLOCK).clamp(1, 64))
}

fn reduce_grid(l: Layout) -> LaunchConfig {
    assert!(
        l.1 <= 65535,
        "batch_norm: {} channels (the CUDA kernels take at most 65535)",
        l.1
    );
    LaunchConfig {
        grid_dim: (parts(l) as u32, l.1 as u32, 1),
        block_dim: (BLOCK as u32, 1, 1),
        shared_mem_bytes: 0,
    }
}

/// One block row per plane, chunks of a plane across the second grid axis.
fn plane_grid((n, c, s): Layout) -> LaunchConfig {
    LaunchConfig {
        grid_dim: (
            (n * c) as u32,
            s.div_ceil(BLOCK * 4).clamp(1, 65535) as u32,
            1,
        ),
        block_dim: (BLOCK as u32, 1, 1),
        shared_mem_bytes: 0,
    }
}

/// A per-channel statistic.
fn vector(x: &CudaStorage, c: usize) -> CudaStorage {
    CudaStorage::alloc(x.device(), DType::F64, c)
}

/// Mean, biased variance and `1/sqrt(var + eps)` per channel.
pub(crate) fn stats(x: &CudaStorage, l: Layout, eps: f64) -> [CudaStorage; 3] {
    let dev = x.device();
    let (n, c, s) = l;
    let partial = CudaStorage::alloc(dev, DType::F64, 2 * c * parts(l));
    Launch::new(dev, &SOURCE, x.dtype(), "bn_stats_partial")
        .buf(x)
        .buf(&partial)
        .int(n as i64)
        .int(c as i64)
        .int(s as i64)
        .run(reduce_grid(l));
    let [mean, var, invstd] = [vector(x, c), vector(x, c), vector(x, c)];
    Launch::new(dev, &SOURCE, x.dtype(), "bn_stats_finish")
        .buf(x)
        .buf(&partial)
        .buf(&mean)
        .buf(&var)
        .buf(&invstd)
        .int(c as i64)
        .int(s as i64)
        .int((n * s) as i64)
        .int(parts(l) as i64)
        .pod(&eps)
        .run(grid_1d(c));
    [mean, var, invstd]
}

/// `1/sqrt(var + eps)` of a variance vector, as f64.
pub(crate) fn invstd(var: &CudaStorage, eps: f64) -> CudaStorage {
    let c = var.len();
    let out = vector(var, c);
    Launch::new(var.device(), &SOURCE, var.dtype(), "bn_invstd")
        .buf(var)
        .buf(&out)
        .int(c as i64)
        .pod(&eps)
        .run(grid_1d(c));
    out
}

/// `(x − mean)·invstd·weight + bias`.
pub(crate) fn apply(
    x: &CudaStorage,
    mean: &CudaStorage,
    invstd: &CudaStorage,
    weight: &CudaStorage,
    bias: &CudaStorage,
    l: Layout,
) -> CudaStorage {
    let dev = x.device();
    let y = CudaStorage::alloc(dev, x.dtype(), x.len());
    Launch::new(dev, &SOURCE, x.dtype(), "bn_apply")
        .buf(x)
        .buf(mean)
        .buf(invstd)
        .buf(weight)
        .buf(bias)
        .buf(&y)
        .int(l.1 as i64)
        .int(l.2 as i64)
        .run(plane_grid(l));
    y
}

/// The gradients to x, weight and bias (see the CPU twin).
pub(crate) fn backward(
    x: &CudaStorage,
    g: &CudaStorage,
    mean: &CudaStorage,
    invstd: &CudaStorage,
    weight: &CudaStorage,
    l: Layout,
    batch_stats: bool,
) -> [CudaStorage; 3] {
    let dev = x.device();
    let (n, c, s) = l;
    let partial = CudaStorage::alloc(dev, DType::F64, 2 * c * parts(l));
    Launch::new(dev, &SOURCE, x.dtype(), "bn_bwd_partial")
        .buf(x)
        .buf(g)
        .buf(mean)
        .buf(&partial)
        .int(n as i64)
        .int(c as i64)
        .int(s as i64)
        .run(reduce_grid(l));
    let coef = CudaStorage::alloc(dev, DType::F64, 3 * c);
    let gw = CudaStorage::alloc(dev, x.dtype(), c);
    let gb = CudaStorage::alloc(dev, x.dtype(), c);
    Launch::new(dev, &SOURCE, x.dtype(), "bn_bwd_finish")
        .buf(&partial)
        .buf(invstd)
        .buf(weight)
        .buf(&coef)
        .buf(&gw)
        .buf(&gb)
        .int(c as i64)
        .int((n * s) as i64)
        .int(parts(l) as i64)
        .i32(batch_stats as i32)
        .run(grid_1d(c));
    let gx = CudaStorage::alloc(dev, x.dtype(), x.len());
    Launch::new(dev, &SOURCE, x.dtype(), "bn_bwd_input")
        .buf(x)
        .buf(g)
        .buf(mean)
        .buf(&coef)
        .buf(&gx)
        .int(c as i64)
        .int(s as i64)
        .run(plane_grid(l));
    [gx, gw, gb]
}

/// The running statistics blended with a batch's (`unbias` scales the
/// batch variance), in the running statistics' element type.
pub(crate) fn update_running(
    old_mean: &CudaStorage,
    old_var: &CudaStorage,
    mean: &CudaStorage,
    var: &CudaStorage,
    momentum: f64,
    unbias: f64,
) -> (CudaStorage, CudaStorage) {
    let dev = old_mean.device();
    let c = mean.len();
    let new_mean = CudaStorage::alloc(dev, old_mean.dtype(), c);
    let new_var = CudaStorage::alloc(dev, old_var.dtype(), c);
    Launch::new(dev, &SOURCE, old_mean.dtype(), "bn_update_running")
        .buf(old_mean)
        .buf(old_var)
        .buf(mean)
        .buf(var)
        .buf(&new_mean)
        .buf(&new_var)
        .int(c as i64)
        .pod(&momentum)
        .pod(&unbias)
        .run(grid_1d(c));
    (new_mean, new_var)
}

//! Softmax and log-softmax on the GPU, forward and backward, along any
//! dimension: a warp or block per contiguous row, or a thread per
//! (outer, inner) position for the other dimensions (e.g. dim 1 of an
//! N×D×H×W cost volume, coalesced over H×W).

use cudarc::driver::LaunchConfig;

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "softmax",
    code: include_str!("softmax.cu"),
};

const BLOCK: u32 = 256;
/// Rows at least this long get a block each, shorter ones a warp.
const BLOCK_ROW: usize = 1024;

/// How a softmax over the middle of [outer, len, inner] is launched:
/// the kernel name's prefix and the launch shape.
fn launch_shape(outer: usize, len: usize, inner: usize) -> (&'static str, LaunchConfig) {
    let rows = |per_block: usize| LaunchConfig {
        grid_dim: (outer.div_ceil(per_block).clamp(1, 1 << 20) as u32, 1, 1),
        block_dim: (BLOCK, 1, 1),
        shared_mem_bytes: 0,
    };
    if inner > 1 {
        ("cols", grid_1d(outer * inner))
    } else if len >= BLOCK_ROW {
        ("rows_block", rows(1))
    } else {
        ("rows_warp", rows((BLOCK / 32) as usize))
    }
}

/// Softmax (or log-softmax when `log`) of `x` viewed as [outer, len, inner].
pub(crate) fn softmax(
    x: &CudaStorage,
    outer: usize,
    len: usize,
    inner: usize,
    log: bool,
) -> CudaStorage {
    let dev = x.device();
    let y = CudaStorage::alloc(dev, x.dtype(), x.len());
    if x.is_empty() {
        return y;
    }
    let (kind, cfg) = launch_shape(outer, len, inner);
    let launch = Launch::new(dev, &SOURCE, x.dtype(), &format!("fwd_{kind}"))
        .buf(x)
        .buf(&y);
    let launch = if kind == "cols" {
        launch.int(outer as i64).int(len as i64).int(inner as i64)
    } else {
        launch.int(outer as i64).int(len as i64)
    };
    launch.i32(log as i32).run(cfg);
    y
}

/// The gradient of softmax (or log-softmax) from its output `y` and the
/// upstream gradient `g`, both viewed as [outer, len, inner].
pub(crate) fn softmax_backward(
    y: &CudaStorage,
    g: &CudaStorage,
    outer: usize,
    len: usize,
    inner: usize,
    log: bool,
) -> CudaStorage {
    let dev = y.device();
    let dx = CudaStorage::alloc(dev, y.dtype(), y.len());
    if y.is_empty() {
        return dx;
    }
    let (kind, cfg) = launch_shape(outer, len, inner);
    let launch = Launch::new(dev, &SOURCE, y.dtype(), &format!("bwd_{kind}"))
        .buf(y)
        .buf(g)
        .buf(&dx);
    let launch = if kind == "cols" {
        launch.int(outer as i64).int(len as i64).int(inner as i64)
    } else {
        launch.int(outer as i64).int(len as i64)
    };
    launch.i32(log as i32).run(cfg);
    dx
}

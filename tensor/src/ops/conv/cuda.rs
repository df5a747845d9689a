//! Convolutions on the GPU: forward, input and weight gradients (and so the
//! transposed convolution, their adjoint), bias add and bias gradient.
//!
//! - `cudnn.rs`: cuDNN where its library loads, algorithms measured once
//!   per problem; for weight gradients the im2col path is timed against
//!   the fastest algorithm on that first call and kept where it is at
//!   least 10% faster (`set_cudnn_log(true)` prints each decision);
//! - `fallback.rs`: im2col + cuBLAS otherwise, or for a problem cuDNN
//!   cannot take, or when `force_conv_fallback(true)` asks for it, and
//!   for every 1×1 convolution at stride 1 without padding (a plain GEMM);
//! - `conv.cu`: the column kernels of the fallback and the bias
//!   kernels both paths use.
//!
//! f32 is computed in strict FP32 unless `set_allow_tf32(true)` lets
//! cuDNN and cuBLAS use TF32 tensor cores: about 3 significant digits per
//! product, several times the throughput on Ampere and later.

mod cudnn;
mod fallback;

use cudarc::driver::LaunchConfig;

use crate::cuda::{grid_1d, settings, CudaStorage, KernelSource, Launch};
use crate::descriptors::Geometry;
use crate::dtype::DType;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "conv",
    code: include_str!("conv.cu"),
};

/// Whether the convolution `g` goes to cuDNN. A 1×1 convolution at stride
/// 1 without padding is a plain GEMM, which cuBLAS does faster (on an H100,
/// 256 → 64 channels at 2×64×128: 0.035 ms against cuDNN's 0.056 ms
/// forward) and without atomics.
fn use_cudnn(g: &Geometry) -> bool {
    !g.pointwise() && !settings::conv_fallback_forced() && crate::cuda::cudnn::present()
}

/// Convolution of `x` by `w` (+ `bias`) with `spatial` (2 or 3) axes.
pub(crate) fn forward(
    x: &CudaStorage,
    w: &CudaStorage,
    bias: Option<&CudaStorage>,
    g: &Geometry,
    spatial: usize,
) -> CudaStorage {
    let (dev, dt) = (x.device(), x.dtype());
    let len = g.batch * g.c_out * g.out_vol();
    let y = if g.col_rows() == 0 || len == 0 {
        CudaStorage::zeros(dev, dt, len)
    } else {
        let y = CudaStorage::alloc(dev, dt, len);
        if !(use_cudnn(g) && cudnn::run(cudnn::Op::Forward, g, spatial, [x, w, &y], None)) {
            fallback::forward(x, w, &y, g);
        }
        y
    };
    if let Some(b) = bias {
        add_bias(&y, b, g.batch, g.c_out, g.out_vol());
    }
    y
}

/// Gradient of the input of the convolution `g`, given its output
/// gradient `gy`.
pub(crate) fn input_grad(
    gy: &CudaStorage,
    w: &CudaStorage,
    g: &Geometry,
    spatial: usize,
) -> CudaStorage {
    let (dev, dt) = (gy.device(), gy.dtype());
    let len = g.batch * g.c_in * g.in_vol();
    if g.c_out == 0 || len == 0 {
        return CudaStorage::zeros(dev, dt, len);
    }
    let dx = CudaStorage::alloc(dev, dt, len);
    if !(use_cudnn(g) && cudnn::run(cudnn::Op::Data, g, spatial, [&dx, w, gy], None)) {
        fallback::input_grad(gy, w, &dx, g);
    }
    dx
}

/// Gradient of the weight of the convolution `g` of `x`, given its output
/// gradient `gy`.
pub(crate) fn weight_grad(
    x: &CudaStorage,
    gy: &CudaStorage,
    g: &Geometry,
    spatial: usize,
) -> CudaStorage {
    let (dev, dt) = (x.device(), x.dtype());
    let len = g.c_out * g.col_rows();
    if g.batch == 0 || len == 0 {
        return CudaStorage::zeros(dev, dt, len);
    }
    let dw = CudaStorage::alloc(dev, dt, len);
    // cuDNN's FP32 3-D weight gradients can be slow (11 ms for 32 → 32
    // channels at 48×64×128 on an H100): the im2col path competes.
    let im2col = || fallback::weight_grad(x, gy, &dw, g);
    if !(use_cudnn(g) && cudnn::run(cudnn::Op::Filter, g, spatial, [x, &dw, gy], Some(&im2col))) {
        im2col();
    }
    dw
}

/// Transposed convolution of `x` by `w`: the input gradient of its adjoint
/// convolution `g` (+ `bias` over `g.c_in` channels).
pub(crate) fn transpose(
    x: &CudaStorage,
    w: &CudaStorage,
    bias: Option<&CudaStorage>,
    g: &Geometry,
    spatial: usize,
) -> CudaStorage {
    let y = input_grad(x, w, g, spatial);
    if let Some(b) = bias {
        add_bias(&y, b, g.batch, g.c_in, g.in_vol());
    }
    y
}

/// `y[i][ch][..] += bias[ch]` for `n` images of `c` planes of `vol` values.
fn add_bias(y: &CudaStorage, bias: &CudaStorage, n: usize, c: usize, vol: usize) {
    let total = n * c * vol;
    Launch::new(y.device(), &SOURCE, y.dtype(), "add_bias")
        .buf(y)
        .buf(bias)
        .int(n as i64)
        .int(c as i64)
        .int(vol as i64)
        .run(grid_1d(total));
}

/// Values of one plane that one block of the bias gradient sums.
const SUM_CHUNK: usize = 1 << 14;
/// Threads per block of the bias-gradient kernels (`SUM_THREADS`).
const SUM_THREADS: u32 = 256;

/// Per-channel sums of `gy` (`n × c × vol`), accumulated in f64 in a fixed
/// order (so the same from run to run, as the CPU's).
pub(crate) fn bias_grad(gy: &CudaStorage, n: usize, c: usize, vol: usize) -> CudaStorage {
    let (dev, dt) = (gy.device(), gy.dtype());
    if n * vol == 0 || c == 0 {
        return CudaStorage::zeros(dev, dt, c);
    }
    let pieces = vol.div_ceil(SUM_CHUNK);
    let blocks = c * n * pieces;
    let partial = CudaStorage::alloc(dev, DType::F64, blocks);
    let block = |grid: usize| LaunchConfig {
        grid_dim: (u32::try_from(grid).expect("bias gradient grid"), 1, 1),
        block_dim: (SUM_THREADS, 1, 1),
        shared_mem_bytes: 0,
    };
    Launch::new(dev, &SOURCE, dt, "channel_partials")
        .buf(gy)
        .buf(&partial)
        .int(n as i64)
        .int(c as i64)
        .int(vol as i64)
        .int(SUM_CHUNK as i64)
        .int(pieces as i64)
        .run(block(blocks));
    let out = CudaStorage::alloc(dev, dt, c);
    Launch::new(dev, &SOURCE, dt, "channel_finish")
        .buf(&partial)
        .buf(&out)
        .int((n * pieces) as i64)
        .run(block(c));
    out
}

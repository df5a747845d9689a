//! Shape operations on the GPU. Every result is contiguous, as on the CPU.
//! Permute, narrow, flip and broadcast are one strided copy: the output's
//! dimensions with their source strides, simplified (size-1 dimensions
//! dropped, neighbours that stay contiguous merged) before the launch. A
//! copy whose source is contiguous along the output's last dimension
//! reads rows; one that moves the input's contiguous dimension elsewhere
//! (e.g. N×C×H×W → N×H×W×C) goes through shared-memory tiles so reads and
//! writes are both coalesced.

use std::sync::Arc;

use cudarc::driver::{CudaSlice, DevicePtr, LaunchConfig};

use crate::cuda::{grid_1d, CudaDevice, CudaStorage, KernelSource, Launch};
use crate::descriptors::PadMode;
use crate::shape::strides;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "shape",
    code: include_str!("shape.cu"),
};

const MAX_DIMS: usize = 8;

/// Last dimensions at least this long are copied by rows.
const ROW_MIN: usize = 64;
/// Both tiled dimensions at least this long use the tiled transpose.
const TILE_MIN: usize = 16;

/// Mirror of the kernels' `Strided`.
#[repr(C)]
#[derive(Copy, Clone)]
struct Strided {
    shape: [i64; MAX_DIMS],
    stride: [i64; MAX_DIMS],
    ndim: i32,
}

impl Strided {
    fn new(dims: &[(usize, i64)]) -> Strided {
        let mut s = Strided {
            shape: [1; MAX_DIMS],
            stride: [0; MAX_DIMS],
            ndim: dims.len() as i32,
        };
        for (d, &(size, stride)) in dims.iter().enumerate() {
            s.shape[d] = size as i64;
            s.stride[d] = stride;
        }
        s
    }
}

/// Mirror of the kernels' `Batch`.
#[repr(C)]
#[derive(Copy, Clone)]
struct Batch {
    shape: [i64; MAX_DIMS],
    in_stride: [i64; MAX_DIMS],
    out_stride: [i64; MAX_DIMS],
    ndim: i32,
}

/// Mirror of the kernels' `Pad`.
#[repr(C)]
#[derive(Copy, Clone)]
struct Pad {
    in_shape: [i64; MAX_DIMS],
    out_shape: [i64; MAX_DIMS],
    out_stride: [i64; MAX_DIMS],
    before: [i64; MAX_DIMS],
    ndim: i32,
}

fn check_ndim(op: &str, n: usize) {
    assert!(
        n <= MAX_DIMS,
        "{op}: the CUDA kernels support at most {MAX_DIMS} dimensions, got {n}"
    );
}

/// Output dimensions `(size, source stride)` without size-1 dimensions and
/// with neighbours merged where the source steps through them as one.
fn simplify(shape: &[usize], stride: &[i64]) -> Vec<(usize, i64)> {
    let mut out: Vec<(usize, i64)> = Vec::new();
    for (&size, &st) in shape.iter().zip(stride) {
        if size == 1 {
            continue;
        }
        match out.last_mut() {
            Some(last) if last.1 == st * size as i64 => *last = (last.0 * size, st),
            _ => out.push((size, st)),
        }
    }
    out
}

/// A contiguous tensor of shape `shape` whose element at index vector `i`
/// is `x[base + Σ i_d · stride_d]`.
pub(crate) fn strided_copy(
    x: &CudaStorage,
    shape: &[usize],
    stride: &[i64],
    base: i64,
) -> CudaStorage {
    let dev = x.device();
    let n: usize = shape.iter().product();
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    if n == 0 {
        return y;
    }
    let dims = simplify(shape, stride);
    check_ndim("strided copy", dims.len());
    let nd = dims.len();
    let last = dims.last().copied().unwrap_or((1, 1));
    // The input's contiguous dim elsewhere than last: tiles, so that both
    // sides are read and written along rows.
    if last.1 != 1 && last.0 >= TILE_MIN {
        if let Some(a) = dims[..nd - 1]
            .iter()
            .position(|d| d.1 == 1 && d.0 >= TILE_MIN)
        {
            transpose_tiled(x, &y, &dims, a, base);
            return y;
        }
    }
    if last.0 >= ROW_MIN {
        copy_rows(x, &y, &dims, base);
        return y;
    }
    Launch::new(dev, &SOURCE, x.dtype(), "copy_flat")
        .buf(x)
        .buf(&y)
        .int(n as i64)
        .int(base)
        .pod(&Strided::new(&dims))
        .run(grid_1d(n));
    y
}

/// Rows of the last simplified dim, each row's source offset computed
/// once per block row.
fn copy_rows(x: &CudaStorage, y: &CudaStorage, dims: &[(usize, i64)], base: i64) {
    let nd = dims.len();
    let (cols, col_stride) = dims[nd - 1];
    let rows = y.len() / cols;
    Launch::new(x.device(), &SOURCE, x.dtype(), "copy_rows")
        .buf(x)
        .buf(y)
        .int(rows as i64)
        .int(cols as i64)
        .int(col_stride)
        .int(base)
        .pod(&Strided::new(&dims[..nd - 1]))
        .run(LaunchConfig {
            grid_dim: (
                cols.div_ceil(256).min(1 << 16) as u32,
                rows.min(65535) as u32,
                1,
            ),
            block_dim: (256, 1, 1),
            shared_mem_bytes: 0,
        });
}

/// The tiled copy of simplified `dims` where dim `a` has source stride 1.
fn transpose_tiled(x: &CudaStorage, y: &CudaStorage, dims: &[(usize, i64)], a: usize, base: i64) {
    let nd = dims.len();
    let shape: Vec<usize> = dims.iter().map(|d| d.0).collect();
    let out_strides = strides(&shape);
    let mut bt = Batch {
        shape: [1; MAX_DIMS],
        in_stride: [0; MAX_DIMS],
        out_stride: [0; MAX_DIMS],
        ndim: 0,
    };
    let mut nbatch = 1;
    for d in (0..nd).filter(|&d| d != a && d != nd - 1) {
        let k = bt.ndim as usize;
        bt.shape[k] = dims[d].0 as i64;
        bt.in_stride[k] = dims[d].1;
        bt.out_stride[k] = out_strides[d] as i64;
        bt.ndim += 1;
        nbatch *= dims[d].0;
    }
    let (na, nb) = (dims[a].0, dims[nd - 1].0);
    let tiles = nbatch * na.div_ceil(32) * nb.div_ceil(32);
    Launch::new(x.device(), &SOURCE, x.dtype(), "transpose_tiled")
        .buf(x)
        .buf(y)
        .int(na as i64)
        .int(nb as i64)
        .int(out_strides[a] as i64)
        .int(dims[nd - 1].1)
        .int(base)
        .int(nbatch as i64)
        .pod(&bt)
        .run(LaunchConfig {
            grid_dim: (tiles.clamp(1, 1 << 20) as u32, 1, 1),
            block_dim: (32, 8, 1),
            shared_mem_bytes: 0,
        });
}

/// Output dim i is input dim `perm[i]`.
pub(crate) fn permute(x: &CudaStorage, shape: &[usize], perm: &[usize]) -> CudaStorage {
    let st = strides(shape);
    let out: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
    let src: Vec<i64> = perm.iter().map(|&p| st[p] as i64).collect();
    strided_copy(x, &out, &src, 0)
}

/// `len` entries of dim `d` from `start`.
pub(crate) fn narrow(
    x: &CudaStorage,
    shape: &[usize],
    d: usize,
    start: usize,
    len: usize,
) -> CudaStorage {
    let st: Vec<i64> = strides(shape).iter().map(|&s| s as i64).collect();
    let mut out = shape.to_vec();
    out[d] = len;
    strided_copy(x, &out, &st, start as i64 * st[d])
}

/// Reversed along the dims where `flip` is true.
pub(crate) fn flip(x: &CudaStorage, shape: &[usize], flip: &[bool]) -> CudaStorage {
    let mut base = 0i64;
    let st: Vec<i64> = strides(shape)
        .iter()
        .zip(shape)
        .zip(flip)
        .map(|((&s, &n), &f)| {
            if f && n > 0 {
                base += (n as i64 - 1) * s as i64;
                -(s as i64)
            } else {
                s as i64
            }
        })
        .collect();
    strided_copy(x, shape, &st, base)
}

/// `x` of shape `shape` materialised as its broadcast to `out`.
pub(crate) fn broadcast_to(x: &CudaStorage, shape: &[usize], out: &[usize]) -> CudaStorage {
    let st: Vec<i64> = crate::shape::broadcast_strides(shape, out)
        .iter()
        .map(|&s| s as i64)
        .collect();
    strided_copy(x, out, &st, 0)
}

/// Host indices copied to the device (a small upload; the kernels read
/// them through their raw address).
fn upload_indices(dev: &Arc<CudaDevice>, v: &[i64]) -> CudaSlice<i64> {
    dev.stream()
        .clone_htod(v)
        .unwrap_or_else(|e| panic!("cuda:{}: copy of indices to device: {e}", dev.ordinal()))
}

fn address(dev: &CudaDevice, s: &CudaSlice<i64>) -> i64 {
    // Event tracking is off, so the guard records nothing.
    s.device_ptr(dev.stream()).0 as i64
}

/// `x` viewed as [outer, size, inner], entries `indices` of the middle dim.
pub(crate) fn index_select(
    x: &CudaStorage,
    outer: usize,
    size: usize,
    inner: usize,
    indices: &[usize],
) -> CudaStorage {
    let dev = x.device();
    let n = outer * indices.len() * inner;
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    if n == 0 {
        return y;
    }
    let idx: Vec<i64> = indices.iter().map(|&i| i as i64).collect();
    let idx = upload_indices(dev, &idx);
    Launch::new(dev, &SOURCE, x.dtype(), "index_select")
        .buf(x)
        .buf(&y)
        .int(address(dev, &idx))
        .int(outer as i64)
        .int(size as i64)
        .int(indices.len() as i64)
        .int(inner as i64)
        .run(grid_1d(n));
    y
}

/// `g` viewed as [outer, indices.len(), inner], each row k added into row
/// `indices[k]` of a zero [outer, size, inner]. Deterministic: every output
/// row sums its sources itself (an inverse index built on the host).
pub(crate) fn index_add(
    g: &CudaStorage,
    outer: usize,
    size: usize,
    inner: usize,
    indices: &[usize],
) -> CudaStorage {
    let dev = g.device();
    let n = outer * size * inner;
    if n == 0 || indices.is_empty() {
        return CudaStorage::zeros(dev, g.dtype(), n);
    }
    // start[j]..start[j + 1]: the positions k with indices[k] == j, in order.
    let mut start = vec![0i64; size + 1];
    for &i in indices {
        start[i + 1] += 1;
    }
    for j in 0..size {
        start[j + 1] += start[j];
    }
    let mut fill = start.clone();
    let mut src = vec![0i64; indices.len()];
    for (k, &i) in indices.iter().enumerate() {
        src[fill[i] as usize] = k as i64;
        fill[i] += 1;
    }
    let (start, src) = (upload_indices(dev, &start), upload_indices(dev, &src));
    let y = CudaStorage::alloc(dev, g.dtype(), n);
    Launch::new(dev, &SOURCE, g.dtype(), "index_add")
        .buf(g)
        .buf(&y)
        .int(address(dev, &start))
        .int(address(dev, &src))
        .int(outer as i64)
        .int(indices.len() as i64)
        .int(size as i64)
        .int(inner as i64)
        .run(grid_1d(n));
    y
}

/// Tensors viewed as [outer, w_i] joined into [outer, Σ w_i].
pub(crate) fn cat(parts: &[(&CudaStorage, usize)], outer: usize) -> CudaStorage {
    let (first, _) = parts[0];
    let dev = first.device();
    let total: usize = parts.iter().map(|p| p.1).sum();
    let y = CudaStorage::alloc(dev, first.dtype(), outer * total);
    let mut off = 0;
    for &(x, w) in parts {
        let n = outer * w;
        if n > 0 {
            Launch::new(dev, &SOURCE, x.dtype(), "copy_into")
                .buf(x)
                .buf(&y)
                .int(outer as i64)
                .int(w as i64)
                .int(total as i64)
                .int(off as i64)
                .run(grid_1d(n));
        }
        off += w;
    }
    y
}

fn pad_table(shape: &[usize], pads: &[(usize, usize)]) -> (Pad, usize) {
    check_ndim("pad", shape.len());
    let out: Vec<usize> = shape
        .iter()
        .zip(pads)
        .map(|(&s, &(a, b))| s + a + b)
        .collect();
    let out_st = strides(&out);
    let mut p = Pad {
        in_shape: [1; MAX_DIMS],
        out_shape: [1; MAX_DIMS],
        out_stride: [0; MAX_DIMS],
        before: [0; MAX_DIMS],
        ndim: shape.len() as i32,
    };
    for d in 0..shape.len() {
        p.in_shape[d] = shape[d] as i64;
        p.out_shape[d] = out[d] as i64;
        p.out_stride[d] = out_st[d] as i64;
        p.before[d] = pads[d].0 as i64;
    }
    (p, out.iter().product())
}

/// `x` of shape `shape` padded by `pads` (one pair per dim).
pub(crate) fn pad(
    x: &CudaStorage,
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> CudaStorage {
    let (table, n) = pad_table(shape, pads);
    let dev = x.device();
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    Launch::new(dev, &SOURCE, x.dtype(), "pad")
        .buf(x)
        .buf(&y)
        .int(n as i64)
        .i32((mode == PadMode::Replicate) as i32)
        .pod(&table)
        .run(grid_1d(n));
    y
}

/// The gradient of `pad` for an input of shape `shape` from the padded
/// gradient `g`.
pub(crate) fn pad_backward(
    g: &CudaStorage,
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> CudaStorage {
    let (table, _) = pad_table(shape, pads);
    match mode {
        // Each input entry has exactly one copy: a strided gather.
        PadMode::Zeros => {
            let st = &table.out_stride[..shape.len()];
            let base: i64 = st.iter().zip(pads).map(|(&s, p)| s * p.0 as i64).sum();
            strided_copy(g, shape, st, base)
        }
        PadMode::Replicate => {
            let dev = g.device();
            let n: usize = shape.iter().product();
            let dx = CudaStorage::alloc(dev, g.dtype(), n);
            Launch::new(dev, &SOURCE, g.dtype(), "pad_replicate_backward")
                .buf(g)
                .buf(&dx)
                .int(n as i64)
                .pod(&table)
                .run(grid_1d(n));
            dx
        }
    }
}

#[cfg(test)]
mod tests {
    use super::simplify;

    #[test]
    fn simplify_merges_contiguous_neighbours() {
        // narrow of dim 1 of [2, 5, 3] to 2 entries: rows of 6 at stride 15.
        assert_eq!(simplify(&[2, 2, 3], &[15, 3, 1]), vec![(2, 15), (6, 1)]);
        // a flip of both dims is one reversed run
        assert_eq!(simplify(&[4, 3], &[-3, -1]), vec![(12, -1)]);
        // broadcast dims merge (stride 0), size-1 dims vanish
        assert_eq!(
            simplify(&[5, 1, 4, 6], &[0, 0, 0, 1]),
            vec![(20, 0), (6, 1)]
        );
        // a transpose keeps both dims
        assert_eq!(simplify(&[3, 2], &[1, 3]), vec![(3, 1), (2, 3)]);
    }
}

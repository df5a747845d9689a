//! Forward convolution: for each tile of output positions of each image,
//! `y[:, tile] = W · cols(x)[:, tile] (+ b)`, tiles in parallel, each with
//! its own scratch and a sequential GEMM. (One tile stream with faer's
//! parallel GEMM was measured on the single-image conv3d benchmarks: no
//! faster in wall time on a loaded machine, and it did about 30% less work
//! per CPU-second.)

use faer::linalg::matmul::matmul;
use faer::{Accum, MatRef, Par};
use rayon::prelude::*;

use super::im2col::TilePlan;
use super::{init_block, tile_len};
use crate::descriptors::Geometry;
use crate::dtype::Element;

/// The output buffer (allocated, not yet initialised), written by parallel
/// tasks at disjoint tiles.
struct Output<T>(*mut T);

// SAFETY: tasks only write through `init_block`, at disjoint tiles.
unsafe impl<T: Send> Send for Output<T> {}
unsafe impl<T: Send> Sync for Output<T> {}

impl<T> Output<T> {
    /// The buffer's start (a method, so closures capture the whole `Output`).
    fn ptr(&self) -> *mut T {
        self.0
    }
}

/// The forward pass of the convolution described by `g`.
pub(crate) fn conv_forward<T: Element>(
    g: &Geometry,
    x: &[T],
    w: &[T],
    bias: Option<&[T]>,
) -> Vec<T> {
    let (c_in, c_out, in_vol, out_vol, rows) =
        (g.c_in, g.c_out, g.in_vol(), g.out_vol(), g.col_rows());
    let size = g.batch * c_out * out_vol;
    if size == 0 {
        return Vec::new();
    }
    let mut y: Vec<T> = Vec::with_capacity(size);
    let pointwise = g.pointwise();
    let tl = tile_len::<T>(rows, out_vol);
    let tiles = out_vol.div_ceil(tl);
    let out = Output(y.as_mut_ptr());
    let lhs = MatRef::from_row_major_slice(w, c_out, rows);
    let scratch = if pointwise { 0 } else { rows * tl };
    let beta = if bias.is_some() {
        Accum::Add
    } else {
        Accum::Replace
    };
    (0..g.batch * tiles).into_par_iter().for_each_init(
        || (vec![T::zero(); scratch], TilePlan::default()),
        |(col, plan), u| {
            let (n, p0) = (u / tiles, (u % tiles) * tl);
            let len = tl.min(out_vol - p0);
            let xn = &x[n * c_in * in_vol..(n + 1) * c_in * in_vol];
            let init = |co: usize| bias.map_or(T::zero(), |b| b[co]);
            // SAFETY: each task sets and writes the columns of its own tile,
            // which lie in the buffer.
            let dst = unsafe {
                init_block(
                    out.ptr().add(n * c_out * out_vol),
                    c_out,
                    out_vol,
                    (p0, len),
                    init,
                )
            };
            let rhs = if pointwise {
                MatRef::from_row_major_slice_with_stride(&xn[p0..], c_in, len, in_vol)
            } else {
                plan.plan(g, p0, p0 + len);
                plan.vol2col(xn, &mut col[..rows * len]);
                MatRef::from_row_major_slice(&col[..rows * len], rows, len)
            };
            matmul(dst, beta, lhs, rhs, T::one(), Par::Seq);
            crate::cpu::simd::clear_upper_registers();
        },
    );
    // SAFETY: the tiles cover every image, channel and position, so every
    // value was set above.
    unsafe { y.set_len(size) };
    y
}

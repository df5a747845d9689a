//! Forward convolution: for each tile of output positions of each image,
//! `y[:, tile] = W · cols(x)[:, tile] (+ b)`, tiles in parallel, each with
//! its own scratch and a sequential GEMM.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::im2col::TilePlan;
use super::{tile_len, Geometry};
use crate::dtype::Element;

/// The output buffer (allocated, not yet initialised), written by parallel
/// tasks at disjoint tiles.
struct Output<T>(*mut T, usize);

// SAFETY: tasks only write through `tile`, at disjoint tiles.
unsafe impl<T: Send> Send for Output<T> {}
unsafe impl<T: Send> Sync for Output<T> {}

impl<T: Copy> Output<T> {
    /// Columns `p0..p0 + len` of the `rows × stride` row-major matrix that
    /// starts at element `start`, row `r` first set to `init(r)`. Setting
    /// the values here, just before GEMM overwrites or adds to them, costs
    /// far less than zeroing the whole output first.
    ///
    /// # Safety
    /// No two live views may overlap; the block must lie in the buffer.
    #[allow(clippy::mut_from_ref)]
    unsafe fn tile(
        &self,
        start: usize,
        rows: usize,
        stride: usize,
        (p0, len): (usize, usize),
        init: impl Fn(usize) -> T,
    ) -> MatMut<'_, T> {
        assert!(start + (rows - 1) * stride + p0 + len <= self.1);
        let base = self.0.add(start + p0);
        for r in 0..rows {
            let row = std::slice::from_raw_parts_mut(
                base.add(r * stride) as *mut std::mem::MaybeUninit<T>,
                len,
            );
            row.fill(std::mem::MaybeUninit::new(init(r)));
        }
        MatMut::from_raw_parts_mut(base, rows, len, stride as isize, 1)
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
    let mut y = Vec::with_capacity(size);
    let pointwise = g.pointwise();
    let tl = tile_len::<T>(rows, out_vol);
    let tiles = out_vol.div_ceil(tl);
    let out = Output(y.as_mut_ptr(), size);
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
            // SAFETY: each task sets and writes the columns of its own tile.
            let dst = unsafe { out.tile(n * c_out * out_vol, c_out, out_vol, (p0, len), init) };
            let rhs = if pointwise {
                MatRef::from_row_major_slice_with_stride(&xn[p0..], c_in, len, in_vol)
            } else {
                plan.plan(g, p0, p0 + len);
                plan.vol2col(xn, &mut col[..rows * len]);
                MatRef::from_row_major_slice(&col[..rows * len], rows, len)
            };
            matmul(dst, beta, lhs, rhs, T::one(), Par::Seq);
            crate::simd::clear_upper_registers();
        },
    );
    // SAFETY: the tiles cover every image, channel and position, so every
    // value was set above.
    unsafe { y.set_len(size) };
    y
}

//! Forward convolution: for each tile of output positions of each image,
//! `y[:, tile] = W · cols(x)[:, tile] (+ b)`, tiles in parallel, each with
//! its own scratch and a sequential GEMM.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::im2col::TilePlan;
use super::{tile_len, Geometry};
use crate::dtype::Element;

/// The output buffer, written by parallel tasks at disjoint positions.
struct Shared<T>(*mut T, usize);

// SAFETY: tasks only write through `columns`, at disjoint tiles.
unsafe impl<T: Send> Send for Shared<T> {}
unsafe impl<T: Send> Sync for Shared<T> {}

impl<T> Shared<T> {
    /// Columns `p0..p0 + len` of the `rows × stride` row-major matrix that
    /// starts at element `start`.
    ///
    /// # Safety
    /// No two live views may overlap; the block must lie in the buffer.
    #[allow(clippy::mut_from_ref)]
    unsafe fn columns(
        &self,
        start: usize,
        rows: usize,
        stride: usize,
        p0: usize,
        len: usize,
    ) -> MatMut<'_, T> {
        assert!(start + (rows - 1) * stride + p0 + len <= self.1);
        MatMut::from_raw_parts_mut(self.0.add(start + p0), rows, len, stride as isize, 1)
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
    let mut y = vec![T::zero(); g.batch * c_out * out_vol];
    if y.is_empty() {
        return y;
    }
    let pointwise = g.pointwise();
    let tl = tile_len::<T>(rows, out_vol);
    let tiles = out_vol.div_ceil(tl);
    let out = Shared(y.as_mut_ptr(), y.len());
    let lhs = MatRef::from_row_major_slice(w, c_out, rows);
    let scratch = if pointwise { 0 } else { rows * tl };
    (0..g.batch * tiles).into_par_iter().for_each_init(
        || (vec![T::zero(); scratch], TilePlan::default()),
        |(col, plan), u| {
            let (n, p0) = (u / tiles, (u % tiles) * tl);
            let len = tl.min(out_vol - p0);
            let xn = &x[n * c_in * in_vol..(n + 1) * c_in * in_vol];
            // SAFETY: each task writes the columns of its own tile.
            let mut dst = unsafe { out.columns(n * c_out * out_vol, c_out, out_vol, p0, len) };
            let beta = match bias {
                Some(b) => {
                    for (co, &bv) in b.iter().enumerate() {
                        dst.as_mut().row_mut(co).fill(bv);
                    }
                    Accum::Add
                }
                None => Accum::Replace,
            };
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
    y
}

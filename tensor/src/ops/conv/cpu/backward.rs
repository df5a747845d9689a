//! Backward kernels of the convolution: input gradient (column gradient
//! `Wᵀ · gy` per tile, scattered back by col2vol), weight gradient
//! (`gy · cols(x)ᵀ` accumulated tile by tile) and bias gradient.

use std::mem::MaybeUninit;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::im2col::TilePlan;
use super::{init_block, tasks, tile_len};
use crate::descriptors::Geometry;
use crate::dtype::Element;

/// Gradient with respect to the input (`batch × c_in × in_vol`) given the
/// output gradient `gy`. Parallel over images × groups of input channels:
/// each task owns its slice of the result, so col2vol needs no locking.
pub(crate) fn conv_input_grad<T: Element>(g: &Geometry, gy: &[T], w: &[T]) -> Vec<T> {
    let (c_in, c_out, in_vol, out_vol, k_vol) =
        (g.c_in, g.c_out, g.in_vol(), g.out_vol(), g.k_vol());
    let size = g.batch * c_in * in_vol;
    if size == 0 || out_vol == 0 || c_out == 0 {
        return vec![T::zero(); size];
    }
    let groups = tasks().div_ceil(g.batch).clamp(1, c_in);
    let group = c_in.div_ceil(groups);
    let mut dx = Vec::with_capacity(size);
    let mut parts = Vec::new();
    for (n, image) in dx.spare_capacity_mut()[..size]
        .chunks_mut(c_in * in_vol)
        .enumerate()
    {
        for (i, part) in image.chunks_mut(group * in_vol).enumerate() {
            parts.push((n, i * group, part));
        }
    }
    let wmat = MatRef::from_row_major_slice(w, c_out, g.col_rows());
    parts.into_par_iter().for_each(|(n, c0, part)| {
        let channels = part.len() / in_vol;
        let rows = channels * k_vol;
        // Wᵀ restricted to this group's rows of the column matrix.
        let wt = wmat.subcols(c0 * k_vol, rows).transpose();
        let gyn = &gy[n * c_out * out_vol..(n + 1) * c_out * out_vol];
        if g.pointwise() {
            // The column gradient is the input gradient: GEMM writes it in
            // place, tile by tile, each tile set just before.
            let tl = tile_len::<T>(channels, out_vol);
            for p0 in (0..out_vol).step_by(tl) {
                let len = tl.min(out_vol - p0);
                // SAFETY: the block lies in this task's part, borrowed
                // exclusively, and is the only view of it.
                let dst = unsafe {
                    init_block(
                        part.as_mut_ptr() as *mut T,
                        channels,
                        in_vol,
                        (p0, len),
                        |_| T::zero(),
                    )
                };
                let rhs = MatRef::from_row_major_slice_with_stride(&gyn[p0..], c_out, len, out_vol);
                matmul(dst, Accum::Replace, wt, rhs, T::one(), Par::Seq);
            }
            crate::cpu::simd::clear_upper_registers();
            return;
        }
        // col2vol adds into the part: zeroed by its own task, in parallel.
        part.fill(MaybeUninit::new(T::zero()));
        // SAFETY: every value of the part was just initialised.
        let dxp = unsafe { &mut *(part as *mut [MaybeUninit<T>] as *mut [T]) };
        let tl = tile_len::<T>(rows, out_vol);
        let mut col = vec![T::zero(); rows * tl];
        let mut plan = TilePlan::default();
        for p0 in (0..out_vol).step_by(tl) {
            let len = tl.min(out_vol - p0);
            let col = &mut col[..rows * len];
            let rhs = MatRef::from_row_major_slice_with_stride(&gyn[p0..], c_out, len, out_vol);
            let dst = MatMut::from_row_major_slice_mut(col, rows, len);
            matmul(dst, Accum::Replace, wt, rhs, T::one(), Par::Seq);
            crate::cpu::simd::clear_upper_registers();
            plan.plan(g, p0, p0 + len);
            plan.col2vol(col, dxp);
        }
    });
    // SAFETY: the parts cover the buffer and each task initialised its own.
    unsafe { dx.set_len(size) };
    dx
}

/// Gradient with respect to the weight (`c_out × c_in·k_vol`) given the
/// input `x` and output gradient `gy`. The tiles of all images are cut into
/// a fixed number of chunks, each summed into its own accumulator in
/// parallel; the accumulators are then added in order, so the result
/// depends only on the shapes and the thread count.
pub(crate) fn conv_weight_grad<T: Element>(g: &Geometry, x: &[T], gy: &[T]) -> Vec<T> {
    let (c_in, c_out, in_vol, out_vol, rows) =
        (g.c_in, g.c_out, g.in_vol(), g.out_vol(), g.col_rows());
    let size = c_out * rows;
    if size == 0 || g.batch == 0 || out_vol == 0 {
        return vec![T::zero(); size];
    }
    let pointwise = g.pointwise();
    let tl = tile_len::<T>(rows, out_vol);
    let tiles = out_vol.div_ceil(tl);
    let units = g.batch * tiles;
    let chunk = units.div_ceil(tasks()).max(1);
    let partials: Vec<Vec<T>> = (0..units.div_ceil(chunk))
        .into_par_iter()
        .map(|ci| {
            let mut acc = vec![T::zero(); size];
            let mut col = vec![T::zero(); if pointwise { 0 } else { rows * tl }];
            let mut plan = TilePlan::default();
            for u in ci * chunk..units.min((ci + 1) * chunk) {
                let (n, p0) = (u / tiles, (u % tiles) * tl);
                let len = tl.min(out_vol - p0);
                let xn = &x[n * c_in * in_vol..(n + 1) * c_in * in_vol];
                let cols = if pointwise {
                    MatRef::from_row_major_slice_with_stride(&xn[p0..], c_in, len, in_vol)
                } else {
                    plan.plan(g, p0, p0 + len);
                    plan.vol2col(xn, &mut col[..rows * len]);
                    MatRef::from_row_major_slice(&col[..rows * len], rows, len)
                };
                let gyt = MatRef::from_row_major_slice_with_stride(
                    &gy[n * c_out * out_vol + p0..],
                    c_out,
                    len,
                    out_vol,
                );
                let dst = MatMut::from_row_major_slice_mut(&mut acc, c_out, rows);
                matmul(dst, Accum::Add, gyt, cols.transpose(), T::one(), Par::Seq);
                crate::cpu::simd::clear_upper_registers();
            }
            acc
        })
        .collect();
    let mut parts = partials.into_iter();
    let mut dw = parts.next().expect("at least one chunk");
    for p in parts {
        dw.iter_mut().zip(&p).for_each(|(a, &b)| *a += b);
    }
    dw
}

/// Per-channel sums of `v` (`n × c × vol`), accumulated in f64.
pub(crate) fn channel_sums<T: Element>(v: &[T], n: usize, c: usize, vol: usize) -> Vec<T> {
    const LANES: usize = 8;
    let mut sums = vec![0f64; c];
    for image in 0..n {
        for (ch, s) in sums.iter_mut().enumerate() {
            let plane = &v[(image * c + ch) * vol..(image * c + ch + 1) * vol];
            // Independent partial sums, so the loop is not one long chain.
            let mut acc = [0f64; LANES];
            let mut chunks = plane.chunks_exact(LANES);
            for ch8 in &mut chunks {
                for (a, &x) in acc.iter_mut().zip(ch8) {
                    *a += x.to_f64_lossy();
                }
            }
            *s += acc.iter().sum::<f64>()
                + chunks
                    .remainder()
                    .iter()
                    .map(|x| x.to_f64_lossy())
                    .sum::<f64>();
        }
    }
    sums.into_iter().map(T::from_f64_lossy).collect()
}

//! Convolutions on the host. One implementation serves both ranks: a 2-D
//! problem is a 3-D one with a unit depth axis. Every kernel works on tiles
//! of output positions: a tile's columns (`vol2col`) fill a bounded scratch
//! buffer that feeds faer's GEMM, and the input gradient scatters a tile's
//! column gradient back (`col2vol`). The full column matrix never exists.
//!
//! - `forward.rs`: y = W · cols(x) (+ b), tiles in parallel;
//! - `backward.rs`: the input gradient (Wᵀ · gy, then col2vol) in parallel over
//!   images × channel groups, and the weight gradient (gy · cols(x)ᵀ) summed
//!   over fixed chunks of tiles;
//! - `im2col.rs`: the tile plans and column gathers both use.
//!
//! The transposed convolution's forward is the input gradient of the
//! adjoint convolution (see `Geometry::transposed`).

mod backward;
mod flipped;
mod forward;
mod im2col;

use std::mem::MaybeUninit;

use faer::MatMut;

pub(crate) use backward::{channel_sums, conv_weight_grad as weight_grad};
pub(crate) use forward::conv_forward as forward;

use crate::descriptors::Geometry;
use crate::dtype::Element;

/// Output positions per tile: a multiple of 96 (a multiple of the GEMM
/// micro-kernel's height for either element type, so no ragged edge) with
/// the tile's `rows` column values near `TILE_BYTES`, which keeps a tile and
/// GEMM's packed panels in a core's L2 between vol2col and GEMM. Measured on
/// the conv3d and conv2d 3×3 benchmarks: 512 KiB with rounding did 20–35%
/// more work per CPU-second than 1 MiB without; 2 MiB and up did far less.
pub(crate) fn tile_len<T>(rows: usize, out_vol: usize) -> usize {
    const TILE_BYTES: usize = 512 << 10;
    const STEP: usize = 96;
    let t = TILE_BYTES / (rows.max(1) * std::mem::size_of::<T>());
    ((t / STEP).max(1) * STEP).min(out_vol).max(1)
}

/// Parallel tasks where the work is cut into a fixed number of pieces: two
/// per thread, so a thread slowed by others on a shared machine can hand
/// work over (four measured no better).
pub(crate) fn tasks() -> usize {
    2 * rayon::current_num_threads()
}

/// Columns `p0..p0 + len` of the `rows × stride` row-major matrix at
/// `base`, row `r` first set to `init(r)`. Setting values just before GEMM
/// overwrites or adds to them costs far less than zeroing a whole output
/// first, and lets outputs be allocated uninitialised.
///
/// # Safety
/// The block must lie in one allocation that the caller may write, and no
/// other reference to it may be live.
pub(crate) unsafe fn init_block<'a, T: Copy>(
    base: *mut T,
    rows: usize,
    stride: usize,
    (p0, len): (usize, usize),
    init: impl Fn(usize) -> T,
) -> MatMut<'a, T> {
    let base = base.add(p0);
    for r in 0..rows {
        let row = std::slice::from_raw_parts_mut(base.add(r * stride) as *mut MaybeUninit<T>, len);
        row.fill(MaybeUninit::new(init(r)));
    }
    MatMut::from_raw_parts_mut(base, rows, len, stride as isize, 1)
}

/// Gradient with respect to the input of the convolution `g`, given the
/// output gradient `gy`: at stride 1 a forward convolution by the flipped
/// weight (`flipped.rs`), otherwise column gradients scattered back.
pub(crate) fn input_grad<T: Element>(g: &Geometry, gy: &[T], w: &[T]) -> Vec<T> {
    match flipped::adjoint(g) {
        Some(adj) => {
            let wf = flipped::flip_weight(w, g.c_out, g.c_in, g.k_vol());
            forward::conv_forward(&adj, gy, &wf, None)
        }
        None => backward::conv_input_grad(g, gy, w),
    }
}

/// The transposed convolution of `x` by `w` (`g` the adjoint convolution's
/// geometry), plus the optional bias of its output channels.
pub(crate) fn transpose<T: Element>(g: &Geometry, x: &[T], w: &[T], bias: Option<&[T]>) -> Vec<T> {
    let mut y = backward::conv_input_grad(g, x, w);
    if let Some(b) = bias {
        let vol = g.in_vol();
        for (i, plane) in y.chunks_mut(vol.max(1)).enumerate() {
            plane.iter_mut().for_each(|v| *v += b[i % g.c_in]);
        }
    }
    y
}

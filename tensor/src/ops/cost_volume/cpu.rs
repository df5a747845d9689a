//! The cost volume on the host: rows copied as shifted slices, parallel
//! over the `N·2F·L` output planes (forward) and the `N·F` feature planes
//! (backward).

use super::View;
use crate::cpu::par::build_chunks;
use crate::dtype::Element;

/// For level `d` of a row of width `w`, the valid output columns
/// `[lo, lo + len)` and where the shifted (second-half) source starts.
/// The first half reads the same columns as it writes.
fn span(view: View, d: usize, w: usize) -> (usize, usize, usize) {
    let len = w.saturating_sub(d);
    match view {
        View::Left => (w - len, len, 0),
        View::Right => (0, len, w - len),
    }
}

/// The volume of `view` from its own features `a` and the other view's
/// `b` (both `N×F×H×W`).
pub(crate) fn cost_volume<T: Element>(
    a: &[T],
    b: &[T],
    (n, f, h, w): (usize, usize, usize, usize),
    levels: usize,
    view: View,
) -> Vec<T> {
    let plane = h * w;
    let len = n * 2 * f * levels * plane;
    build_chunks(len, plane, len, |p, slice: &mut [T]| {
        let d = p % levels;
        let k = (p / levels) % (2 * f);
        let b_idx = p / (levels * 2 * f);
        let (src, shifted) = if k < f {
            (&a[(b_idx * f + k) * plane..][..plane], false)
        } else {
            (&b[(b_idx * f + k - f) * plane..][..plane], true)
        };
        let (lo, len, from) = span(view, d, w);
        let read = if shifted { from } else { lo };
        for (orow, srow) in slice.chunks_mut(w).zip(src.chunks(w)) {
            orow[lo..lo + len].copy_from_slice(&srow[read..read + len]);
        }
    })
}

/// The gradients of the view's own features and of the other view's,
/// given the volume's gradient `g`.
pub(crate) fn cost_volume_backward<T: Element>(
    g: &[T],
    (n, f, h, w): (usize, usize, usize, usize),
    levels: usize,
    view: View,
) -> (Vec<T>, Vec<T>) {
    let plane = h * w;
    // half 0: the view's own features; half 1: the shifted ones.
    let grad_half = |half: usize| {
        let len = n * f * plane;
        build_chunks(len, plane, levels * len, |p, gp: &mut [T]| {
            let (b_idx, k) = (p / f, p % f);
            for d in 0..levels {
                let src = &g[((b_idx * 2 * f + half * f + k) * levels + d) * plane..][..plane];
                let (lo, len, from) = span(view, d, w);
                let write = if half == 1 { from } else { lo };
                for (grow, srow) in gp.chunks_mut(w).zip(src.chunks(w)) {
                    for (o, &v) in grow[write..write + len].iter_mut().zip(&srow[lo..lo + len]) {
                        *o += v;
                    }
                }
            }
        })
    };
    (grad_half(0), grad_half(1))
}

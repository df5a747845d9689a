//! The concatenation cost volume of SPEC §2: from left and right features
//! `N×F×H×W`, a volume `N×2F×L×H×W`.
//!
//! Left view, level d, column x: channels `0..F` = fL(x), `F..2F` =
//! fR(x − d), all zero where x − d < 0. Right view: `0..F` = fR(x),
//! `F..2F` = fL(x + d), all zero where x + d ≥ W. Rows are copied as
//! shifted slices; parallel over the `N·2F·L` output planes (forward) and
//! the `N·F` feature planes (backward).

use crate::ops::par::build_chunks;
use crate::tensor::Tensor;

/// Which view's volume: its own features come first, the other view's
/// features shifted by the disparity level follow.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum View {
    Left,
    Right,
}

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

fn layout(op: &str, left: &Tensor, right: &Tensor) -> (usize, usize, usize, usize) {
    let s = left.shape();
    assert!(
        s.len() == 4 && right.shape() == s && left.dtype() == right.dtype(),
        "{op}: left features {:?} ({}) and right features {:?} ({}) must be the same N×F×H×W",
        s,
        left.dtype(),
        right.shape(),
        right.dtype()
    );
    (s[0], s[1], s[2], s[3])
}

impl Tensor {
    /// The cost volume of one view from left features `self` and right
    /// features `right` (both `N×F×H×W`), with `levels` disparity levels.
    pub fn cost_volume(&self, right: &Tensor, levels: usize, view: View) -> Tensor {
        let (n, f, h, w) = layout("cost_volume", self, right);
        let (own, other) = match view {
            View::Left => (self, right),
            View::Right => (right, self),
        };
        let plane = h * w;
        let shape = [n, 2 * f, levels, h, w];
        #[cfg(feature = "cuda")]
        if let Some([a, b]) = crate::cuda::on_gpu("cost_volume", [own, other]) {
            let right_view = view == View::Right;
            let out = crate::cuda::cost_volume::cost_volume(a, b, [n, f, h, w], levels, right_view);
            return Tensor::from_cuda(out, shape.to_vec());
        }
        crate::dispatch_dtype!(self.dtype(), T => {
            let (a, b) = (own.as_slice::<T>(), other.as_slice::<T>());
            let len = n * 2 * f * levels * plane;
            let out = build_chunks(len, plane, len, |p, slice: &mut [T]| {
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
            });
            Tensor::from_vec(out, &shape)
        })
    }

    /// Gradients of `cost_volume` with respect to the left and the right
    /// features, given the volume's gradient `self` (`N×2F×L×H×W`).
    pub fn cost_volume_backward(&self, view: View) -> (Tensor, Tensor) {
        let s = self.shape();
        assert!(
            s.len() == 5 && s[1].is_multiple_of(2),
            "cost_volume_backward: gradient of shape {s:?} is not N×2F×L×H×W"
        );
        let (n, f, levels, h, w) = (s[0], s[1] / 2, s[2], s[3], s[4]);
        #[cfg(feature = "cuda")]
        if let Some(g) = self.cuda_storage() {
            let dims = [n, f, h, w];
            let (own, other) = crate::cuda::cost_volume::cost_volume_backward(
                g,
                dims,
                levels,
                view == View::Right,
            );
            let (own, other) = (
                Tensor::from_cuda(own, dims.to_vec()),
                Tensor::from_cuda(other, dims.to_vec()),
            );
            return match view {
                View::Left => (own, other),
                View::Right => (other, own),
            };
        }
        let plane = h * w;
        crate::dispatch_dtype!(self.dtype(), T => {
            let g = self.as_slice::<T>();
            // half 0: the view's own features; half 1: the shifted ones.
            let grad_half = |half: usize| {
                let len = n * f * plane;
                let out = build_chunks(len, plane, levels * len, |p, gp: &mut [T]| {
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
                });
                Tensor::from_vec(out, &[n, f, h, w])
            };
            let (own, other) = (grad_half(0), grad_half(1));
            match view {
                View::Left => (own, other),
                View::Right => (other, own),
            }
        })
    }
}

//! The concatenation cost volume of SPEC §2: from left and right features
//! `N×F×H×W`, a volume `N×2F×L×H×W`.
//!
//! Left view, level d, column x: channels `0..F` = fL(x), `F..2F` =
//! fR(x − d), all zero where x − d < 0. Right view: `0..F` = fR(x),
//! `F..2F` = fL(x + d), all zero where x + d ≥ W. Rows are copied as
//! shifted slices; parallel over the `N·2F·L` output planes (forward) and
//! the `N·F` feature planes (backward).

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

/// Which view's volume: its own features come first, the other view's
/// features shifted by the disparity level follow.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum View {
    Left,
    Right,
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
        let dims = layout("cost_volume", self, right);
        let (n, f, h, w) = dims;
        let (own, other) = match view {
            View::Left => (self, right),
            View::Right => (right, self),
        };
        let shape = [n, 2 * f, levels, h, w];
        match operands("cost_volume", [own, other]) {
            Operands::Cpu([a, b]) => crate::dispatch_dtype!(a.dtype(), T => Tensor::from_vec(
                cpu::cost_volume(a.as_slice::<T>(), b.as_slice::<T>(), dims, levels, view),
                &shape,
            )),
            #[cfg(feature = "cuda")]
            Operands::Cuda([a, b]) => {
                let right_view = view == View::Right;
                let out = cuda::cost_volume(a, b, [n, f, h, w], levels, right_view);
                Tensor::from_cuda(out, shape.to_vec())
            }
        }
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
        let (own, other) = match operands("cost_volume_backward", [self]) {
            Operands::Cpu([g]) => crate::dispatch_dtype!(g.dtype(), T => {
                let (own, other) = cpu::cost_volume_backward(g.as_slice::<T>(), (n, f, h, w), levels, view);
                (Tensor::from_vec(own, &[n, f, h, w]), Tensor::from_vec(other, &[n, f, h, w]))
            }),
            #[cfg(feature = "cuda")]
            Operands::Cuda([g]) => {
                let dims = [n, f, h, w];
                let (own, other) = cuda::cost_volume_backward(g, dims, levels, view == View::Right);
                (
                    Tensor::from_cuda(own, dims.to_vec()),
                    Tensor::from_cuda(other, dims.to_vec()),
                )
            }
        };
        match view {
            View::Left => (own, other),
            View::Right => (other, own),
        }
    }
}

//! The concatenation cost volume of SPEC §2, and its gradient as a
//! differentiable op (the volume is linear in both feature maps, so its
//! gradient's gradient is the volume again).

use tensor::View;

use crate::Var;

/// Which feature map a gradient of the cost volume is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The left features (`self` of [`Var::cost_volume`]).
    Left,
    /// The right features.
    Right,
}

impl Var {
    /// The cost volume `N×2F×L×H×W` of `view` from left features `self`
    /// and right features `right` (`N×F×H×W`); gradients to both.
    pub fn cost_volume(&self, right: &Var, levels: usize, view: View) -> Var {
        let y = self.value().cost_volume(&right.value(), levels, view);
        Var::from_op_with_graph(
            "cost_volume",
            y,
            &[self, right],
            move |g| {
                let (gl, gr) = g.cost_volume_backward(view);
                vec![Some(gl), Some(gr)]
            },
            move |g, _| {
                vec![
                    Some(g.cost_volume_backward(view, Side::Left)),
                    Some(g.cost_volume_backward(view, Side::Right)),
                ]
            },
        )
    }

    /// The gradient of [`Var::cost_volume`] to the features of `side`,
    /// `self` being the volume's gradient (`N×2F×L×H×W`). Linear; its
    /// gradient is the volume of that side's features (zeros on the
    /// other).
    pub fn cost_volume_backward(&self, view: View, side: Side) -> Var {
        let g = self.value();
        let levels = g.shape()[2];
        let (gl, gr) = g.cost_volume_backward(view);
        let part = if side == Side::Left { gl } else { gr };
        Var::from_op_with_graph(
            "cost_volume_backward",
            part,
            &[self],
            move |u| {
                let zero = u.zeros_like();
                let (l, r) = if side == Side::Left {
                    (u, &zero)
                } else {
                    (&zero, u)
                };
                vec![Some(l.cost_volume(r, levels, view))]
            },
            move |u, _| {
                let zero = Var::constant(u.value().zeros_like());
                let (l, r) = if side == Side::Left {
                    (u, &zero)
                } else {
                    (&zero, u)
                };
                vec![Some(l.cost_volume(r, levels, view))]
            },
        )
    }
}

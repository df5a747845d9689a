//! The concatenation cost volume of SPEC §2.

use tensor::View;

use crate::Var;

impl Var {
    /// The cost volume `N×2F×L×H×W` of `view` from left features `self`
    /// and right features `right` (`N×F×H×W`); gradients to both.
    pub fn cost_volume(&self, right: &Var, levels: usize, view: View) -> Var {
        let y = self.value().cost_volume(&right.value(), levels, view);
        Var::from_op("cost_volume", y, &[self, right], move |g| {
            let (gl, gr) = g.cost_volume_backward(view);
            vec![Some(gl), Some(gr)]
        })
    }
}

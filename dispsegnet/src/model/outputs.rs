//! What the network returns.

use autograd::Var;
use tensor::View;

/// The network's outputs for one view, at the input's resolution but for
/// `embedding_lo`.
#[derive(Clone)]
pub struct ViewOutputs {
    /// Soft-argmin disparity D_init, `N×1×H×W`, in pixels.
    pub disp_init: Var,
    /// Refined disparity D, `N×1×H×W` (D_init when refinement is off).
    pub disp: Var,
    /// Class logits, `N×classes×H×W`.
    pub logits: Var,
    /// Embedding, `N×E×H×W`.
    pub embedding: Var,
    /// The embedding before its resize, at 1/8 of the padded input
    /// (`N×E×H'/8×W'/8`, H' and W' rounded up to multiples of 64, as the
    /// PyTorch peer returns it): the smoothness loss reads its semantic
    /// edges here (SPEC §4, revision 2).
    pub embedding_lo: Var,
}

/// Both views' outputs.
#[derive(Clone)]
pub struct Outputs {
    pub left: ViewOutputs,
    pub right: ViewOutputs,
}

impl Outputs {
    pub fn view(&self, v: View) -> &ViewOutputs {
        match v {
            View::Left => &self.left,
            View::Right => &self.right,
        }
    }
}

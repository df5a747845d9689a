//! Batch normalisation over `N×C×…` inputs (statistics per channel).

use tensor::{ChannelStats, DType, Tensor};

use crate::Var;

impl Var {
    /// Batch normalisation by the batch's own statistics (biased variance),
    /// which are returned too, for the caller to blend into its running
    /// ones (`ChannelStats::update_running`) when it chooses. Gradients flow
    /// to the input, weight and bias.
    pub fn batch_norm_training(&self, weight: &Var, bias: &Var, eps: f64) -> (Var, ChannelStats) {
        let x = self.value();
        let w = weight.value();
        let (y, stats) = x.batch_norm_train(&w, &bias.value(), eps);
        let out = normalised(self, weight, bias, y, (&stats.mean, &stats.invstd), true);
        (out, stats)
    }

    /// Batch normalisation. In training, normalises by the batch's own
    /// statistics (biased variance) and returns the updated running
    /// statistics `(1 − momentum)·old + momentum·batch` (the variance
    /// unbiased); in evaluation, normalises by the running statistics and
    /// returns None. Gradients flow to the input, weight and bias.
    #[allow(clippy::too_many_arguments)]
    pub fn batch_norm(
        &self,
        weight: &Var,
        bias: &Var,
        running_mean: &Tensor,
        running_var: &Tensor,
        training: bool,
        momentum: f64,
        eps: f64,
    ) -> (Var, Option<(Tensor, Tensor)>) {
        if training {
            let (out, stats) = self.batch_norm_training(weight, bias, eps);
            let running = stats.update_running(running_mean, running_var, momentum);
            return (out, Some(running));
        }
        let x = self.value();
        let c = x.shape().get(1).copied().unwrap_or(0);
        for (name, t) in [("running_mean", running_mean), ("running_var", running_var)] {
            assert!(
                t.shape() == [c],
                "batch_norm: {name} of shape {:?} for input of shape {:?}",
                t.shape(),
                x.shape()
            );
        }
        // f64 statistics on the running statistics' device.
        let mean = running_mean.to_dtype(DType::F64);
        let invstd = running_var.batch_norm_invstd(eps);
        let y = x.batch_norm_apply(&mean, &invstd, &weight.value(), &bias.value());
        (
            normalised(self, weight, bias, y, (&mean, &invstd), false),
            None,
        )
    }
}

/// The recorded op: `y`, normalised from `x` by `(mean, invstd)` (the
/// batch's own statistics in training, the running ones otherwise).
fn normalised(
    x: &Var,
    weight: &Var,
    bias: &Var,
    y: Tensor,
    (mean, invstd): (&Tensor, &Tensor),
    training: bool,
) -> Var {
    let (xv, w) = (x.value(), weight.value());
    let (mean, invstd) = (mean.clone(), invstd.clone());
    Var::from_op("batch_norm", y, &[x, weight, bias], move |g| {
        let (gx, gw, gb) = xv.batch_norm_backward(g, &mean, &invstd, &w, training);
        vec![Some(gx), Some(gw), Some(gb)]
    })
}

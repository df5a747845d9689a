//! Batch normalisation over `N×C×…` inputs (statistics per channel).

use tensor::{DType, Tensor};

use crate::Var;

impl Var {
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
        let x = self.value();
        let w = weight.value();
        let (y, mean, invstd, running) = if training {
            let (y, stats) = x.batch_norm_train(&w, &bias.value(), eps);
            let running = stats.update_running(running_mean, running_var, momentum);
            (y, stats.mean, stats.invstd, Some(running))
        } else {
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
            let y = x.batch_norm_apply(&mean, &invstd, &w, &bias.value());
            (y, mean, invstd, None)
        };
        let out = Var::from_op("batch_norm", y, &[self, weight, bias], move |g| {
            let (gx, gw, gb) = x.batch_norm_backward(g, &mean, &invstd, &w, training);
            vec![Some(gx), Some(gw), Some(gb)]
        });
        (out, running)
    }
}

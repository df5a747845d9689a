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
        let out = normalised(
            self,
            weight,
            bias,
            y,
            (&stats.mean, &stats.invstd),
            Some(eps),
        );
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
            normalised(self, weight, bias, y, (&mean, &invstd), None),
            None,
        )
    }
}

/// The recorded op: `y`, normalised from `x` by `(mean, invstd)` (the
/// batch's own statistics, taken with `batch_eps`, in training; the
/// running ones, constants, otherwise).
fn normalised(
    x: &Var,
    weight: &Var,
    bias: &Var,
    y: Tensor,
    (mean, invstd): (&Tensor, &Tensor),
    batch_eps: Option<f64>,
) -> Var {
    let (xv, w) = (x.value(), weight.value());
    let (mean, invstd) = (mean.clone(), invstd.clone());
    let (gxv, gwv, gmean, ginvstd) = (xv.clone(), w.clone(), mean.clone(), invstd.clone());
    let training = batch_eps.is_some();
    Var::from_op_with_graph(
        "batch_norm",
        y,
        &[x, weight, bias],
        move |g| {
            let (gx, gw, gb) = xv.batch_norm_backward(g, &mean, &invstd, &w, training);
            vec![Some(gx), Some(gw), Some(gb)]
        },
        move |g, n| {
            let (x, w) = (n.input(0, &gxv), n.input(1, &gwv));
            let stats = match batch_eps {
                Some(eps) => Stats::of_batch(&x, eps),
                None => Stats::running(&x, &gmean, &ginvstd),
            };
            graph_backward(g, &x, &w, &stats, training)
        },
    )
}

/// The statistics a graph-building rule normalises by, per channel and
/// shaped `1×C×1…` to broadcast.
struct Stats {
    /// `x − mean`.
    centred: Var,
    invstd: Var,
    /// The axes the statistics are taken over (all but the channels).
    dims: Vec<isize>,
}

impl Stats {
    /// The batch's own, as functions of `x` (so that their derivatives
    /// take part): mean, biased variance, `1/√(var + eps)`.
    fn of_batch(x: &Var, eps: f64) -> Stats {
        let dims = channel_dims(x);
        let centred = x.sub(&x.mean(&dims, true));
        let invstd = centred
            .square()
            .mean(&dims, true)
            .add_scalar(eps)
            .powf(-0.5);
        Stats {
            centred,
            invstd,
            dims,
        }
    }

    /// The running statistics (f64 `[C]`), constants.
    fn running(x: &Var, mean: &Tensor, invstd: &Tensor) -> Stats {
        let v = x.value();
        let shape = channel_shape(v.shape());
        let cast = |t: &Tensor| Var::constant(t.to_dtype(v.dtype()).reshape(&shape));
        Stats {
            centred: x.sub(&cast(mean)),
            invstd: cast(invstd),
            dims: channel_dims(x),
        }
    }
}

/// Every axis but the channel one.
fn channel_dims(x: &Var) -> Vec<isize> {
    (0..x.shape().len() as isize).filter(|&d| d != 1).collect()
}

/// `1×C×1…` for an `N×C×…` shape.
fn channel_shape(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    s[1] = shape[1];
    s
}

/// The gradients to x, weight and bias in `Var` ops. With the batch's
/// statistics, `gx = w·invstd·(g − mean(g) − x̂·mean(g·x̂))`; with
/// constant ones, `gx = w·invstd·g`.
fn graph_backward(g: &Var, x: &Var, w: &Var, stats: &Stats, training: bool) -> Vec<Option<Var>> {
    let dims = &stats.dims;
    let xhat = stats.centred.mul(&stats.invstd);
    let w_c = w.reshape(&channel_shape(&x.shape()));
    let inner = if training {
        let mean_g = g.mean(dims, true);
        let mean_gx = g.mul(&xhat).mean(dims, true);
        g.sub(&mean_g).sub(&xhat.mul(&mean_gx))
    } else {
        g.clone()
    };
    let gx = inner.mul(&stats.invstd).mul(&w_c);
    let gw = g.mul(&xhat).sum(dims, false);
    let gb = g.sum(dims, false);
    vec![Some(gx), Some(gw), Some(gb)]
}

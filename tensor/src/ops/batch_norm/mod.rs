//! Batch-normalisation kernels over `N×C×…` inputs (statistics per channel,
//! over the batch and every spatial position): the per-channel statistics,
//! the normalising affine map, the backward pass and the running-statistics
//! update. Every sum accumulates in f64; the loops run in parallel over
//! channels, each channel's maps done right after its sums. The
//! per-channel statistics are f64 tensors `[C]` on the input's device (on
//! a GPU they never travel to the host), in f64 whatever the input's type:
//! the CPU kernels take them in f64, and the sums behind them are f64.

mod cpu;
#[cfg(feature = "cuda")]
pub(crate) mod cuda;

use crate::dtype::DType;
use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

/// Per-channel statistics of a batch over the `count` values each channel
/// holds: f64 tensors `[C]` on the input's device.
#[derive(Clone, Debug)]
pub struct ChannelStats {
    pub mean: Tensor,
    /// The biased variance.
    pub var: Tensor,
    /// `1 / sqrt(var + eps)`, with the eps the statistics were taken for.
    pub invstd: Tensor,
    pub count: usize,
}

/// `(N, C, S)`: batch, channels and values per plane of an `N×C×…` shape.
fn layout(shape: &[usize], op: &str) -> (usize, usize, usize) {
    assert!(
        shape.len() >= 2,
        "{op}: input of shape {shape:?} has no channel dimension (need N×C×…)"
    );
    (shape[0], shape[1], shape[2..].iter().product())
}

impl Tensor {
    /// Batch normalisation by the batch's own statistics (training): per
    /// channel (dim 1) of an `N×C×…` tensor, the mean and biased variance
    /// over the batch and all spatial positions, then
    /// `(x − mean)/sqrt(var + eps)·weight + bias`. Returns the output and
    /// the statistics. Each channel is normalised right after its
    /// statistics are taken, while its values are still in cache.
    pub fn batch_norm_train(
        &self,
        weight: &Tensor,
        bias: &Tensor,
        eps: f64,
    ) -> (Tensor, ChannelStats) {
        let (n, c, s) = layout(self.shape(), "batch_norm");
        check_param("weight", weight, c, self);
        check_param("bias", bias, c, self);
        assert!(
            n * s > 0,
            "batch_norm: input of shape {:?} has no values per channel",
            self.shape()
        );
        match operands("batch_norm", [self, weight, bias]) {
            Operands::Cpu([x, weight, bias]) => {
                let (w, b) = (weight.to_vec_f64(), bias.to_vec_f64());
                let (y, stats) = cpu::train(x, (&w, &b), eps, (n, c, s));
                let var: Vec<f64> = stats.iter().map(|p| p.1).collect();
                let stats = ChannelStats {
                    mean: Tensor::from_vec(stats.iter().map(|p| p.0).collect::<Vec<f64>>(), &[c]),
                    invstd: Tensor::from_vec(
                        var.iter()
                            .map(|&v| cpu::invstd(v, eps))
                            .collect::<Vec<f64>>(),
                        &[c],
                    ),
                    var: Tensor::from_vec(var, &[c]),
                    count: n * s,
                };
                (y, stats)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, w, b]) => {
                let [mean, var, invstd] = cuda::stats(x, (n, c, s), eps);
                let y = cuda::apply(x, &mean, &invstd, w, b, (n, c, s));
                let vector = |v| Tensor::from_cuda(v, vec![c]);
                let stats = ChannelStats {
                    mean: vector(mean),
                    var: vector(var),
                    invstd: vector(invstd),
                    count: n * s,
                };
                (Tensor::from_cuda(y, self.shape().to_vec()), stats)
            }
        }
    }

    /// `1 / sqrt(self + eps)` of a variance vector `[C]` (any element
    /// type): the f64 `invstd` that `batch_norm_apply` takes, on the same
    /// device (evaluation with the running variance).
    pub fn batch_norm_invstd(&self, eps: f64) -> Tensor {
        assert!(
            self.ndim() == 1,
            "batch_norm: variance of shape {:?} is not a vector [C]",
            self.shape()
        );
        match operands("batch_norm_invstd", [self]) {
            Operands::Cpu([var]) => {
                let v: Vec<f64> = var
                    .to_vec_f64()
                    .iter()
                    .map(|&v| cpu::invstd(v, eps))
                    .collect();
                Tensor::from_vec(v, var.shape())
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([v]) => Tensor::from_cuda(cuda::invstd(v, eps), self.shape().to_vec()),
        }
    }

    /// `y = (x − mean)·invstd·weight + bias`, per channel, with given
    /// statistics (evaluation; `mean`, `invstd` f64 `[C]`, `weight`,
    /// `bias` of shape `[C]` and the input's type, all on its device).
    pub fn batch_norm_apply(
        &self,
        mean: &Tensor,
        invstd: &Tensor,
        weight: &Tensor,
        bias: &Tensor,
    ) -> Tensor {
        let (n, c, s) = layout(self.shape(), "batch_norm");
        check_param("weight", weight, c, self);
        check_param("bias", bias, c, self);
        check_stat("mean", mean, c);
        check_stat("invstd", invstd, c);
        match operands("batch_norm", [self, mean, invstd, weight, bias]) {
            Operands::Cpu([x, mean, invstd, weight, bias]) => {
                let (w, b) = (weight.to_vec_f64(), bias.to_vec_f64());
                let stats = (mean.as_slice::<f64>(), invstd.as_slice::<f64>());
                cpu::apply(x, stats, (&w, &b), (n, c, s))
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, m, is, w, b]) => Tensor::from_cuda(
                cuda::apply(x, m, is, w, b, (n, c, s)),
                self.shape().to_vec(),
            ),
        }
    }

    /// Backward of batch normalisation at input `self`, upstream `g`:
    /// returns the gradients to x, weight and bias. With `batch_stats` the
    /// mean and invstd (f64 `[C]`) are the batch's own (training), so the
    /// gradient to x also flows through them; otherwise they are constants
    /// (evaluation). Each channel's sums and its gradient are computed
    /// together, while its values are still in cache.
    pub fn batch_norm_backward(
        &self,
        g: &Tensor,
        mean: &Tensor,
        invstd: &Tensor,
        weight: &Tensor,
        batch_stats: bool,
    ) -> (Tensor, Tensor, Tensor) {
        let (n, c, s) = layout(self.shape(), "batch_norm_backward");
        assert!(
            g.shape() == self.shape() && g.dtype() == self.dtype(),
            "batch_norm_backward: gradient of shape {:?} ({}) for input {:?} ({})",
            g.shape(),
            g.dtype(),
            self.shape(),
            self.dtype()
        );
        check_param("weight", weight, c, self);
        check_stat("mean", mean, c);
        check_stat("invstd", invstd, c);
        match operands("batch_norm_backward", [self, g, mean, invstd, weight]) {
            Operands::Cpu([x, g, mean, invstd, weight]) => {
                let w = weight.to_vec_f64();
                let stats = (mean.as_slice::<f64>(), invstd.as_slice::<f64>());
                cpu::backward(x, g, stats, &w, (n, c, s), batch_stats)
            }
            #[cfg(feature = "cuda")]
            Operands::Cuda([x, gs, m, is, w]) => {
                let [gx, gw, gb] = cuda::backward(x, gs, m, is, w, (n, c, s), batch_stats);
                (
                    Tensor::from_cuda(gx, self.shape().to_vec()),
                    Tensor::from_cuda(gw, vec![c]),
                    Tensor::from_cuda(gb, vec![c]),
                )
            }
        }
    }
}

fn check_param(name: &str, p: &Tensor, c: usize, x: &Tensor) {
    assert!(
        p.shape() == [c] && p.dtype() == x.dtype(),
        "batch_norm: {name} of shape {:?} ({}) for input of shape {:?} ({}); need [{c}]",
        p.shape(),
        p.dtype(),
        x.shape(),
        x.dtype()
    );
}

fn check_stat(name: &str, t: &Tensor, c: usize) {
    assert!(
        t.shape() == [c] && t.dtype() == DType::F64,
        "batch_norm: {name} of shape {:?} ({}); need f64 [{c}]",
        t.shape(),
        t.dtype()
    );
}

impl ChannelStats {
    /// The running statistics after this batch: `(1 − m)·old + m·batch`,
    /// with the batch variance made unbiased (as PyTorch keeps it), in the
    /// running statistics' element type and on their device (which must be
    /// the statistics' own).
    pub fn update_running(
        &self,
        running_mean: &Tensor,
        running_var: &Tensor,
        momentum: f64,
    ) -> (Tensor, Tensor) {
        let c = self.mean.numel();
        for (name, t) in [("running_mean", running_mean), ("running_var", running_var)] {
            assert!(
                t.shape() == [c],
                "batch_norm: {name} of shape {:?} for {c} channels",
                t.shape()
            );
        }
        assert_eq!(
            running_mean.dtype(),
            running_var.dtype(),
            "batch_norm: running_mean and running_var element types differ"
        );
        assert!(
            self.count > 1,
            "batch_norm: training needs more than one value per channel (got {})",
            self.count
        );
        let unbias = self.count as f64 / (self.count - 1) as f64;
        match operands(
            "batch_norm: running statistics",
            [running_mean, running_var, &self.mean, &self.var],
        ) {
            Operands::Cpu([om, ov, m, v]) => (
                cpu::blend_running(om, m, momentum, 1.0),
                cpu::blend_running(ov, v, momentum, unbias),
            ),
            #[cfg(feature = "cuda")]
            Operands::Cuda([om, ov, m, v]) => {
                let (nm, nv) = cuda::update_running(om, ov, m, v, momentum, unbias);
                (
                    Tensor::from_cuda(nm, vec![c]),
                    Tensor::from_cuda(nv, vec![c]),
                )
            }
        }
    }
}

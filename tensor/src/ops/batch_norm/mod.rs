//! Batch-normalisation kernels over `N×C×…` inputs (statistics per channel,
//! over the batch and every spatial position): the per-channel statistics,
//! the normalising affine map, the backward pass and the running-statistics
//! update. Every sum accumulates in f64; the loops run in parallel over
//! channels, each channel's maps done right after its sums. The
//! per-channel statistics are f64 tensors `[C]` on the input's device (on
//! a GPU they never travel to the host), in f64 whatever the input's type:
//! the CPU kernels take them in f64, and the sums behind them are f64.

mod sums;

use sums::F64Sums;

use crate::dtype::{DType, Element};
use crate::ops::avx2::avx2_dispatch;
use crate::ops::par::build_channels;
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

/// `(x − mean)·invstd·weight + bias` of one channel's planes.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn normalise<T: Element>(
    x: &[T],
    planes: &mut [&mut [T]],
    c: usize,
    s: usize,
    ch: usize,
    mean: f64,
    invstd: f64,
    weight: f64,
    bias: f64,
) {
    let m = T::from_f64_lossy(mean);
    let a = T::from_f64_lossy(weight * invstd);
    let sh = T::from_f64_lossy(bias);
    for (b, out) in planes.iter_mut().enumerate() {
        let xp = &x[(b * c + ch) * s..(b * c + ch + 1) * s];
        for (o, &v) in out.iter_mut().zip(xp) {
            *o = (v - m) * a + sh;
        }
    }
}

/// Mean and biased variance of one channel: two passes within each plane
/// (a plane stays in cache), planes merged with Chan's pairwise formula.
#[inline(always)]
fn channel_stats<T: F64Sums>(x: &[T], n: usize, c: usize, s: usize, ch: usize) -> (f64, f64) {
    let (mut count, mut mean, mut m2) = (0f64, 0f64, 0f64);
    for b in 0..n {
        let plane = &x[(b * c + ch) * s..(b * c + ch + 1) * s];
        let ns = s as f64;
        let pm = T::sum_f64(plane) / ns;
        let pm2 = T::sum_sq_dev(plane, pm);
        let total = count + ns;
        let delta = pm - mean;
        mean += delta * ns / total;
        m2 += pm2 + delta * delta * count * ns / total;
        count = total;
    }
    (mean, m2 / count)
}

/// Statistics of channel `ch`, then its normalised planes.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn train_channel<T: F64Sums>(
    x: &[T],
    planes: &mut [&mut [T]],
    c: usize,
    s: usize,
    ch: usize,
    weight: f64,
    bias: f64,
    eps: f64,
) -> (f64, f64) {
    let (mean, var) = channel_stats(x, planes.len(), c, s, ch);
    normalise(
        x,
        planes,
        c,
        s,
        ch,
        mean,
        1.0 / (var + eps).sqrt(),
        weight,
        bias,
    );
    (mean, var)
}

/// The sums (Σ g, Σ g·(x − mean)) of channel `ch`, then its planes of the
/// gradient to x: `A·g + B·(x − mean) + C`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn backward_channel<T: F64Sums>(
    x: &[T],
    g: &[T],
    planes: &mut [&mut [T]],
    c: usize,
    s: usize,
    ch: usize,
    mean: f64,
    invstd: f64,
    weight: f64,
    batch_stats: bool,
) -> (f64, f64) {
    let n = planes.len();
    let plane = |b: usize| (b * c + ch) * s..(b * c + ch + 1) * s;
    // Plain loops (no iterator adaptors taking closures): they stay inside
    // the AVX2 copy of this function.
    let (mut sg, mut sgx) = (0.0, 0.0);
    for b in 0..n {
        let (a, d) = T::sums_g_gx(&g[plane(b)], &x[plane(b)], mean);
        sg += a;
        sgx += d;
    }
    let count = (n * s) as f64;
    let a = weight * invstd;
    let (bb, cc) = if batch_stats {
        (-a * invstd * invstd * sgx / count, -a * sg / count)
    } else {
        (0.0, 0.0)
    };
    let (a, bb, cc, m) = (
        T::from_f64_lossy(a),
        T::from_f64_lossy(bb),
        T::from_f64_lossy(cc),
        T::from_f64_lossy(mean),
    );
    for (b, out) in planes.iter_mut().enumerate() {
        let r = plane(b);
        for ((o, &gv), &xv) in out.iter_mut().zip(&g[r.clone()]).zip(&x[r]) {
            *o = a * gv + bb * (xv - m) + cc;
        }
    }
    (sg, sgx)
}

avx2_dispatch! {
    fn train_channel_fast<T: F64Sums>(x: &[T], planes: &mut [&mut [T]], c: usize, s: usize, ch: usize, weight: f64, bias: f64, eps: f64) -> (f64, f64) = train_channel;
}
avx2_dispatch! {
    fn normalise_fast<T: Element>(x: &[T], planes: &mut [&mut [T]], c: usize, s: usize, ch: usize, mean: f64, invstd: f64, weight: f64, bias: f64) -> () = normalise;
}
avx2_dispatch! {
    fn backward_channel_fast<T: F64Sums>(x: &[T], g: &[T], planes: &mut [&mut [T]], c: usize, s: usize, ch: usize, mean: f64, invstd: f64, weight: f64, batch_stats: bool) -> (f64, f64) = backward_channel;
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
        #[cfg(feature = "cuda")]
        if let Some([x, w, b]) = crate::cuda::on_gpu("batch_norm", [self, weight, bias]) {
            let [mean, var, invstd] = crate::cuda::batch_norm::stats(x, (n, c, s), eps);
            let y = crate::cuda::batch_norm::apply(x, &mean, &invstd, w, b, (n, c, s));
            let vector = |v| Tensor::from_cuda(v, vec![c]);
            let stats = ChannelStats {
                mean: vector(mean),
                var: vector(var),
                invstd: vector(invstd),
                count: n * s,
            };
            return (Tensor::from_cuda(y, self.shape().to_vec()), stats);
        }
        let (w, b) = (weight.to_vec_f64(), bias.to_vec_f64());
        let (y, stats) = crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let (y, stats) = build_channels(n, c, s, 3 * x.len(), |ch, planes| {
                train_channel_fast(x, planes, c, s, ch, w[ch], b[ch], eps)
            });
            (Tensor::from_vec(y, self.shape()), stats)
        });
        let var: Vec<f64> = stats.iter().map(|p| p.1).collect();
        let stats = ChannelStats {
            mean: Tensor::from_vec(stats.iter().map(|p| p.0).collect::<Vec<f64>>(), &[c]),
            invstd: Tensor::from_vec(
                var.iter().map(|&v| invstd(v, eps)).collect::<Vec<f64>>(),
                &[c],
            ),
            var: Tensor::from_vec(var, &[c]),
            count: n * s,
        };
        (y, stats)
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
        #[cfg(feature = "cuda")]
        if let Some(v) = self.cuda_storage() {
            let out = crate::cuda::batch_norm::invstd(v, eps);
            return Tensor::from_cuda(out, self.shape().to_vec());
        }
        let v: Vec<f64> = self.to_vec_f64().iter().map(|&v| invstd(v, eps)).collect();
        Tensor::from_vec(v, self.shape())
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
        #[cfg(feature = "cuda")]
        if let Some([x, m, is, w, b]) =
            crate::cuda::on_gpu("batch_norm", [self, mean, invstd, weight, bias])
        {
            let y = crate::cuda::batch_norm::apply(x, m, is, w, b, (n, c, s));
            return Tensor::from_cuda(y, self.shape().to_vec());
        }
        let (w, b) = (weight.to_vec_f64(), bias.to_vec_f64());
        let (mean, invstd) = (mean.as_slice::<f64>(), invstd.as_slice::<f64>());
        crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let (y, _) = build_channels(n, c, s, x.len(), |ch, planes| {
                normalise_fast(x, planes, c, s, ch, mean[ch], invstd[ch], w[ch], b[ch])
            });
            Tensor::from_vec(y, self.shape())
        })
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
        #[cfg(feature = "cuda")]
        if let Some([x, gs, m, is, w]) =
            crate::cuda::on_gpu("batch_norm_backward", [self, g, mean, invstd, weight])
        {
            let [gx, gw, gb] =
                crate::cuda::batch_norm::backward(x, gs, m, is, w, (n, c, s), batch_stats);
            return (
                Tensor::from_cuda(gx, self.shape().to_vec()),
                Tensor::from_cuda(gw, vec![c]),
                Tensor::from_cuda(gb, vec![c]),
            );
        }
        let w = weight.to_vec_f64();
        let (mean, invstd) = (mean.as_slice::<f64>(), invstd.as_slice::<f64>());
        crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let gs = g.as_slice::<T>();
            let (gx, sums) = build_channels(n, c, s, 5 * x.len(), |ch, planes| {
                backward_channel_fast(x, gs, planes, c, s, ch, mean[ch], invstd[ch], w[ch], batch_stats)
            });
            let gw: Vec<T> = (0..c)
                .map(|ch| T::from_f64_lossy(sums[ch].1 * invstd[ch]))
                .collect();
            let gb: Vec<T> = sums.iter().map(|p| T::from_f64_lossy(p.0)).collect();
            (
                Tensor::from_vec(gx, self.shape()),
                Tensor::from_vec(gw, &[c]),
                Tensor::from_vec(gb, &[c]),
            )
        })
    }
}

fn invstd(var: f64, eps: f64) -> f64 {
    1.0 / (var + eps).sqrt()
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
        #[cfg(feature = "cuda")]
        if let Some([om, ov, m, v]) = crate::cuda::on_gpu(
            "batch_norm: running statistics",
            [running_mean, running_var, &self.mean, &self.var],
        ) {
            let (nm, nv) = crate::cuda::batch_norm::update_running(om, ov, m, v, momentum, unbias);
            return (
                Tensor::from_cuda(nm, vec![c]),
                Tensor::from_cuda(nv, vec![c]),
            );
        }
        let blend = |old: &Tensor, new: &Tensor, scale: f64| {
            let v: Vec<f64> = old
                .to_vec_f64()
                .iter()
                .zip(new.as_slice::<f64>())
                .map(|(o, b)| (1.0 - momentum) * o + momentum * b * scale)
                .collect();
            Tensor::from_vec(v, &[c]).to_dtype(old.dtype())
        };
        (
            blend(running_mean, &self.mean, 1.0),
            blend(running_var, &self.var, unbias),
        )
    }
}

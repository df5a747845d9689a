//! Batch-normalisation kernels over `N×C×…` inputs (statistics per channel,
//! over the batch and every spatial position): the per-channel statistics,
//! the normalising affine map, the backward pass and the running-statistics
//! update. Every sum accumulates in f64; the loops run in parallel over
//! channels (reductions) or over `N·C` planes (element-wise maps).

use num_traits::Zero;

use crate::dtype::Element;
use crate::ops::par::{for_each_chunk, map_range};
use crate::tensor::Tensor;

/// Per-channel statistics of a batch: mean and biased variance over the
/// `count` values each channel holds.
#[derive(Clone, Debug)]
pub struct ChannelStats {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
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

/// Sum of a slice in f64, with independent accumulators so the loop
/// vectorises.
fn sum_f64<T: Element>(x: &[T]) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().map(|v| v.to_f64_lossy()).sum();
    for c in chunks {
        for j in 0..8 {
            acc[j] += c[j].to_f64_lossy();
        }
    }
    acc.iter().sum::<f64>() + rest
}

/// Σ (x − m)² in f64.
fn sum_sq_dev<T: Element>(x: &[T], m: f64) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest: f64 = chunks
        .remainder()
        .iter()
        .map(|v| (v.to_f64_lossy() - m).powi(2))
        .sum();
    for c in chunks {
        for j in 0..8 {
            let d = c[j].to_f64_lossy() - m;
            acc[j] += d * d;
        }
    }
    acc.iter().sum::<f64>() + rest
}

/// (Σ g, Σ g·(x − m)) in f64.
fn sums_g_gx<T: Element>(g: &[T], x: &[T], m: f64) -> (f64, f64) {
    let mut sg = [0f64; 8];
    let mut sgx = [0f64; 8];
    let gc = g.chunks_exact(8);
    let xc = x.chunks_exact(8);
    let (mut rg, mut rgx) = (0.0, 0.0);
    for (&gv, &xv) in gc.remainder().iter().zip(xc.remainder()) {
        rg += gv.to_f64_lossy();
        rgx += gv.to_f64_lossy() * (xv.to_f64_lossy() - m);
    }
    for (a, b) in gc.zip(xc) {
        for j in 0..8 {
            let gv = a[j].to_f64_lossy();
            sg[j] += gv;
            sgx[j] += gv * (b[j].to_f64_lossy() - m);
        }
    }
    (sg.iter().sum::<f64>() + rg, sgx.iter().sum::<f64>() + rgx)
}

/// Mean and biased variance of one channel: two passes within each plane
/// (a plane stays in cache), planes merged with Chan's pairwise formula.
fn channel_stats<T: Element>(x: &[T], n: usize, c: usize, s: usize, ch: usize) -> (f64, f64) {
    let (mut count, mut mean, mut m2) = (0f64, 0f64, 0f64);
    for b in 0..n {
        let plane = &x[(b * c + ch) * s..(b * c + ch + 1) * s];
        let ns = s as f64;
        let pm = sum_f64(plane) / ns;
        let pm2 = sum_sq_dev(plane, pm);
        let total = count + ns;
        let delta = pm - mean;
        mean += delta * ns / total;
        m2 += pm2 + delta * delta * count * ns / total;
        count = total;
    }
    (mean, m2 / count)
}

impl Tensor {
    /// Mean and biased variance of every channel (dim 1) of an `N×C×…`
    /// tensor, over the batch and all spatial positions.
    pub fn batch_norm_stats(&self) -> ChannelStats {
        let (n, c, s) = layout(self.shape(), "batch_norm");
        assert!(
            n * s > 0,
            "batch_norm: input of shape {:?} has no values per channel",
            self.shape()
        );
        let stats: Vec<(f64, f64)> = crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            map_range(c, x.len(), |ch| channel_stats(x, n, c, s, ch))
        });
        ChannelStats {
            mean: stats.iter().map(|p| p.0).collect(),
            var: stats.iter().map(|p| p.1).collect(),
            count: n * s,
        }
    }

    /// `y = (x − mean)·invstd·weight + bias`, per channel (`mean`, `invstd`
    /// of length C; `weight`, `bias` tensors of shape `[C]`).
    pub fn batch_norm_apply(
        &self,
        mean: &[f64],
        invstd: &[f64],
        weight: &Tensor,
        bias: &Tensor,
    ) -> Tensor {
        let (_, c, s) = layout(self.shape(), "batch_norm");
        check_param("weight", weight, c, self);
        check_param("bias", bias, c, self);
        assert!(mean.len() == c && invstd.len() == c);
        let w = weight.to_vec_f64();
        let b = bias.to_vec_f64();
        crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let mut y = vec![T::zero(); x.len()];
            for_each_chunk(&mut y, s, x.len(), |p, out| {
                let ch = p % c;
                let m = T::from_f64_lossy(mean[ch]);
                let a = T::from_f64_lossy(w[ch] * invstd[ch]);
                let sh = T::from_f64_lossy(b[ch]);
                for (o, &v) in out.iter_mut().zip(&x[p * s..(p + 1) * s]) {
                    *o = (v - m) * a + sh;
                }
            });
            Tensor::from_vec(y, self.shape())
        })
    }

    /// Backward of `batch_norm_apply` at input `self`, upstream `g`:
    /// returns the gradients to x, weight and bias. With `batch_stats` the
    /// mean and invstd are the batch's own (training), so the gradient to x
    /// also flows through them; otherwise they are constants (evaluation).
    pub fn batch_norm_backward(
        &self,
        g: &Tensor,
        mean: &[f64],
        invstd: &[f64],
        weight: &Tensor,
        batch_stats: bool,
    ) -> (Tensor, Tensor, Tensor) {
        let (n, c, s) = layout(self.shape(), "batch_norm_backward");
        assert_eq!(
            g.shape(),
            self.shape(),
            "batch_norm_backward: gradient of shape {:?} for input {:?}",
            g.shape(),
            self.shape()
        );
        check_param("weight", weight, c, self);
        let w = weight.to_vec_f64();
        let count = (n * s) as f64;
        crate::dispatch_dtype!(self.dtype(), T => {
            let x = self.as_slice::<T>();
            let gs = g.as_slice::<T>();
            let sums: Vec<(f64, f64)> = map_range(c, 2 * x.len(), |ch| {
                (0..n).fold((0.0, 0.0), |acc, b| {
                    let r = (b * c + ch) * s..(b * c + ch + 1) * s;
                    let (a, d) = sums_g_gx(&gs[r.clone()], &x[r], mean[ch]);
                    (acc.0 + a, acc.1 + d)
                })
            });
            // gx = A·g + B·(x − mean) + C per channel.
            let coef: Vec<(T, T, T, T)> = (0..c)
                .map(|ch| {
                    let a = w[ch] * invstd[ch];
                    let (bb, cc) = if batch_stats {
                        let (sg, sgx) = sums[ch];
                        (-a * invstd[ch] * invstd[ch] * sgx / count, -a * sg / count)
                    } else {
                        (0.0, 0.0)
                    };
                    (
                        T::from_f64_lossy(a),
                        T::from_f64_lossy(bb),
                        T::from_f64_lossy(cc),
                        T::from_f64_lossy(mean[ch]),
                    )
                })
                .collect();
            let mut gx = vec![T::zero(); x.len()];
            for_each_chunk(&mut gx, s, 2 * x.len(), |p, out| {
                let (a, bb, cc, m) = coef[p % c];
                let r = p * s..(p + 1) * s;
                for ((o, &gv), &xv) in out.iter_mut().zip(&gs[r.clone()]).zip(&x[r]) {
                    *o = a * gv + bb * (xv - m) + cc;
                }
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

impl ChannelStats {
    /// `1 / sqrt(var + eps)` per channel.
    pub fn invstd(&self, eps: f64) -> Vec<f64> {
        self.var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect()
    }

    /// The running statistics after this batch: `(1 − m)·old + m·batch`,
    /// with the batch variance made unbiased (as PyTorch keeps it).
    pub fn update_running(
        &self,
        running_mean: &Tensor,
        running_var: &Tensor,
        momentum: f64,
    ) -> (Tensor, Tensor) {
        let c = self.mean.len();
        for (name, t) in [("running_mean", running_mean), ("running_var", running_var)] {
            assert!(
                t.shape() == [c],
                "batch_norm: {name} of shape {:?} for {c} channels",
                t.shape()
            );
        }
        assert!(
            self.count > 1,
            "batch_norm: training needs more than one value per channel (got {})",
            self.count
        );
        let unbias = self.count as f64 / (self.count - 1) as f64;
        let blend = |old: &Tensor, new: &[f64], scale: f64| {
            let v: Vec<f64> = old
                .to_vec_f64()
                .iter()
                .zip(new)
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

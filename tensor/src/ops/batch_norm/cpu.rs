//! Batch normalisation on the host: in parallel over channels, each
//! channel's maps done right after its sums (f64), while its values are
//! still in cache.

mod sums;

use sums::F64Sums;

use crate::cpu::isa::{isa_dispatch, Isa};
use crate::cpu::par::build_channels;
use crate::dtype::Element;
use crate::tensor::Tensor;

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
    // the vector-width copies of this function (`isa_dispatch!`).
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

isa_dispatch! {
    fn train_channel_fast<T: F64Sums>(x: &[T], planes: &mut [&mut [T]], c: usize, s: usize, ch: usize, weight: f64, bias: f64, eps: f64) -> (f64, f64) = train_channel;
}
isa_dispatch! {
    fn normalise_fast<T: Element>(x: &[T], planes: &mut [&mut [T]], c: usize, s: usize, ch: usize, mean: f64, invstd: f64, weight: f64, bias: f64) -> () = normalise;
}
isa_dispatch! {
    fn backward_channel_fast<T: F64Sums>(x: &[T], g: &[T], planes: &mut [&mut [T]], c: usize, s: usize, ch: usize, mean: f64, invstd: f64, weight: f64, batch_stats: bool) -> (f64, f64) = backward_channel;
}

pub(crate) fn invstd(var: f64, eps: f64) -> f64 {
    1.0 / (var + eps).sqrt()
}

/// The normalised batch and each channel's (mean, biased variance).
pub(crate) fn train(
    x: &Tensor,
    (w, b): (&[f64], &[f64]),
    eps: f64,
    (n, c, s): (usize, usize, usize),
) -> (Tensor, Vec<(f64, f64)>) {
    crate::dispatch_dtype!(x.dtype(), T => {
        let xs = x.as_slice::<T>();
        let (y, stats) = build_channels(n, c, s, 3 * xs.len(), |ch, planes| {
            train_channel_fast(Isa::best(), xs, planes, c, s, ch, w[ch], b[ch], eps)
        });
        (Tensor::from_vec(y, x.shape()), stats)
    })
}

/// `(x − mean)·invstd·weight + bias` per channel.
pub(crate) fn apply(
    x: &Tensor,
    (mean, invstd): (&[f64], &[f64]),
    (w, b): (&[f64], &[f64]),
    (n, c, s): (usize, usize, usize),
) -> Tensor {
    crate::dispatch_dtype!(x.dtype(), T => {
        let xs = x.as_slice::<T>();
        let (y, _) = build_channels(n, c, s, xs.len(), |ch, planes| {
            normalise_fast(Isa::best(), xs, planes, c, s, ch, mean[ch], invstd[ch], w[ch], b[ch])
        });
        Tensor::from_vec(y, x.shape())
    })
}

/// The gradients to x, weight and bias.
pub(crate) fn backward(
    x: &Tensor,
    g: &Tensor,
    (mean, invstd): (&[f64], &[f64]),
    w: &[f64],
    (n, c, s): (usize, usize, usize),
    batch_stats: bool,
) -> (Tensor, Tensor, Tensor) {
    crate::dispatch_dtype!(x.dtype(), T => {
        let xs = x.as_slice::<T>();
        let gs = g.as_slice::<T>();
        let (gx, sums) = build_channels(n, c, s, 5 * xs.len(), |ch, planes| {
            backward_channel_fast(Isa::best(), xs, gs, planes, c, s, ch, mean[ch], invstd[ch], w[ch], batch_stats)
        });
        let gw: Vec<T> = (0..c)
            .map(|ch| T::from_f64_lossy(sums[ch].1 * invstd[ch]))
            .collect();
        let gb: Vec<T> = sums.iter().map(|p| T::from_f64_lossy(p.0)).collect();
        (
            Tensor::from_vec(gx, x.shape()),
            Tensor::from_vec(gw, &[c]),
            Tensor::from_vec(gb, &[c]),
        )
    })
}

/// `(1 − momentum)·old + momentum·scale·new`, in `old`'s element type.
pub(crate) fn blend_running(old: &Tensor, new: &Tensor, momentum: f64, scale: f64) -> Tensor {
    let v: Vec<f64> = old
        .to_vec_f64()
        .iter()
        .zip(new.as_slice::<f64>())
        .map(|(o, b)| (1.0 - momentum) * o + momentum * b * scale)
        .collect();
    Tensor::from_vec(v, old.shape()).to_dtype(old.dtype())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rng;

    /// The three per-channel loops of `T`, on one path: outputs and sums.
    fn run<T: F64Sums>(isa: Isa, x: &[T], g: &[T], (n, c, s): (usize, usize, usize)) -> Vec<f64> {
        let mut out = Vec::new();
        for ch in 0..c {
            let mut bufs = [(); 3].map(|_| vec![T::zero(); n * c * s]);
            let [a, b, d] = &mut bufs;
            // Channel ch's planes: every c-th plane from the ch-th.
            fn planes<T>(v: &mut [T], s: usize, c: usize, ch: usize) -> Vec<&mut [T]> {
                v.chunks_mut(s).skip(ch).step_by(c).collect()
            }
            let (m, var) =
                train_channel_fast(isa, x, &mut planes(a, s, c, ch), c, s, ch, 1.5, -0.5, 1e-5);
            let invstd = 1.0 / (var + 1e-5).sqrt();
            normalise_fast(
                isa,
                x,
                &mut planes(b, s, c, ch),
                c,
                s,
                ch,
                m,
                invstd,
                1.5,
                -0.5,
            );
            let (sg, sgx) = backward_channel_fast(
                isa,
                x,
                g,
                &mut planes(d, s, c, ch),
                c,
                s,
                ch,
                m,
                invstd,
                1.5,
                true,
            );
            out.extend([m, var, sg, sgx]);
            for buf in &bufs {
                out.extend(buf.iter().map(|v| v.to_f64_lossy()));
            }
        }
        out
    }

    fn check<T: F64Sums>() {
        // An odd plane size: vector bodies and scalar tails.
        let shape = (2, 3, 1001);
        let mut rng = Rng::new(5);
        let len = shape.0 * shape.1 * shape.2;
        let x = Tensor::randn(&[len], 0.5, 2.0, T::DTYPE, &mut rng);
        let g = Tensor::randn(&[len], 0.0, 1.0, T::DTYPE, &mut rng);
        let (x, g) = (x.as_slice::<T>(), g.as_slice::<T>());
        let want = run(Isa::Portable, x, g, shape);
        for isa in Isa::all_supported() {
            let got = run(isa, x, g, shape);
            let same = got
                .iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(
                same,
                "batch norm ({}) on {isa:?} differs from the portable path",
                T::DTYPE
            );
        }
    }

    /// Every vector-width path gives the portable path's bits.
    #[test]
    fn same_bits_on_every_path() {
        check::<f32>();
        check::<f64>();
    }
}

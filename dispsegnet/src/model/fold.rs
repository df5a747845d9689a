//! Batch-norm folded into the convolution before it, for inference: in
//! evaluation mode BN is the per-channel affine map `y·s + (β − μ·s)` with
//! `s = γ / √(σ² + ε)`, so `bn(conv(x, W)) = conv(x, W·s) + (β − μ·s)`: one
//! pass over the output instead of two, and no normalised copy. The folded
//! weight and bias are made once per change of the weight or of the
//! batch-norm's parameters and statistics (a change gives those tensors new
//! storage, which is what the cache compares), not once per call.
//!
//! Only under `no_grad` with the batch-norm in evaluation mode: a forward
//! that is differentiated keeps the two ops, so gradients reach γ and β.

use std::sync::Mutex;

use autograd::Var;
use layers::BatchNorm;
use tensor::{DType, Tensor};

/// Whether a block should take its folded path now.
fn applies<const D: usize>(bn: &BatchNorm<D>) -> bool {
    !bn.is_training() && !autograd::is_grad_enabled()
}

/// The folded weight and bias of one conv → batch-norm pair, with the
/// tensors and the `eps` they were made from.
struct Folded {
    from: [Tensor; 5],
    eps: f64,
    weight: Tensor,
    bias: Tensor,
}

/// One pair's folded parameters, remade when any input tensor or `eps`
/// changes.
#[derive(Default)]
pub(crate) struct FoldCache(Mutex<Option<Folded>>);

impl FoldCache {
    /// `bn(conv(x))` for a convolution without bias: `conv(weight, bias)`
    /// runs the caller's convolution. Folded where that applies; otherwise
    /// the two ops, and in training the cache is dropped (its tensors go
    /// stale at the next optimiser step and would only keep the old weights
    /// alive).
    pub(crate) fn conv_then_bn<const D: usize>(
        &self,
        weight: &Var,
        bn: &BatchNorm<D>,
        out_axis: usize,
        conv: impl FnOnce(&Var, Option<&Var>) -> Var,
    ) -> Var {
        if applies(bn) {
            let (w, b) = self.get(weight, bn, out_axis);
            return conv(&Var::constant(w), Some(&Var::constant(b)));
        }
        if bn.is_training() {
            *self.lock() = None;
        }
        bn.forward(&conv(weight, None))
    }

    /// The weight and bias of the convolution equal to conv `weight` (no
    /// bias) followed by `bn` in evaluation mode. `out_axis` is the weight's
    /// output-channel axis (0 for a convolution, 1 for a transposed one).
    fn get<const D: usize>(
        &self,
        weight: &Var,
        bn: &BatchNorm<D>,
        out_axis: usize,
    ) -> (Tensor, Tensor) {
        self.get_with(weight, bn, out_axis, fold)
    }

    /// `get` with the fold given: the tests pass one that re-enters the
    /// cache on its own thread, as a rayon task handed to a waiting thread
    /// would.
    fn get_with<const D: usize>(
        &self,
        weight: &Var,
        bn: &BatchNorm<D>,
        out_axis: usize,
        fold: impl FnOnce(&[Tensor; 5], f64, usize) -> (Tensor, Tensor),
    ) -> (Tensor, Tensor) {
        let from = [
            weight.value(),
            bn.weight.value(),
            bn.bias.value(),
            bn.running_mean.get(),
            bn.running_var.get(),
        ];
        // The lock is held to look and to store, never while folding: the
        // fold's kernels run on rayon, and a thread waiting for them may be
        // handed another forward through this pair (a `par_iter` over
        // pairs), which would then wait for a lock its own thread holds.
        // Two threads that miss at once both fold, to the same values.
        if let Some(f) = self.lock().as_ref() {
            if f.eps == bn.eps && f.from.iter().zip(&from).all(|(a, b)| a.same_storage(b)) {
                return (f.weight.clone(), f.bias.clone());
            }
        }
        let (weight, bias) = fold(&from, bn.eps, out_axis);
        *self.lock() = Some(Folded {
            from,
            eps: bn.eps,
            weight: weight.clone(),
            bias: bias.clone(),
        });
        (weight, bias)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Folded>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// `W·s` and `β − μ·s`, computed in f64 and rounded once to the weight's
/// element type.
fn fold([w, gamma, beta, mean, var]: &[Tensor; 5], eps: f64, out_axis: usize) -> (Tensor, Tensor) {
    let f64_of = |t: &Tensor| t.to_dtype(DType::F64);
    let scale = f64_of(gamma).div(&f64_of(var).add_scalar(eps).sqrt());
    let bias = f64_of(beta).sub(&f64_of(mean).mul(&scale));
    let mut shape = vec![1; w.ndim()];
    shape[out_axis] = scale.numel();
    let weight = f64_of(w).mul(&scale.reshape(&shape));
    (weight.to_dtype(w.dtype()), bias.to_dtype(w.dtype()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use layers::Module;
    use tensor::Rng;

    #[test]
    fn the_folded_convolution_is_the_convolution_then_batch_norm() {
        let mut rng = Rng::new(5);
        let x = Tensor::randn(&[2, 3, 6, 7], 0.0, 1.0, DType::F64, &mut rng);
        let w = Tensor::randn(&[4, 3, 3, 3], 0.0, 1.0, DType::F64, &mut rng);
        let stats: Vec<Tensor> = (0..4)
            .map(|i| {
                Tensor::rand_uniform(&[4], 0.5 + i as f64, 1.5 + i as f64, DType::F64, &mut rng)
            })
            .collect();
        let (gamma, beta, mean, var) = (&stats[0], &stats[1], &stats[2], &stats[3]);
        let p = tensor::ConvParams::new(&[1, 1], &[1, 1], &[1, 1]);
        let want =
            x.conv(&w, None, &p)
                .batch_norm_apply(mean, &var.batch_norm_invstd(1e-5), gamma, beta);
        let from = [
            w.clone(),
            gamma.clone(),
            beta.clone(),
            mean.clone(),
            var.clone(),
        ];
        let (fw, fb) = fold(&from, 1e-5, 0);
        let got = x.conv(&fw, Some(&fb), &p);
        let err = got
            .to_vec_f64()
            .iter()
            .zip(want.to_vec_f64())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "folded differs by {err}");
    }

    #[test]
    fn a_change_of_eps_makes_the_fold_again() {
        let mut rng = Rng::new(6);
        let w = Var::constant(Tensor::randn(&[4, 3, 3, 3], 0.0, 1.0, DType::F64, &mut rng));
        let mut bn = layers::BatchNorm2d::new(4);
        bn.to_dtype(DType::F64);
        bn.running_var
            .set(Tensor::rand_uniform(&[4], 0.5, 1.5, DType::F64, &mut rng));
        let cache = FoldCache::default();
        let (w1, _) = cache.get(&w, &bn, 0);
        bn.eps = 0.5;
        let (w2, _) = cache.get(&w, &bn, 0);
        let (want, _) = fold(
            &[
                w.value(),
                bn.weight.value(),
                bn.bias.value(),
                bn.running_mean.get(),
                bn.running_var.get(),
            ],
            0.5,
            0,
        );
        assert!(
            w1.to_vec_f64() != w2.to_vec_f64(),
            "the fold of the old eps was kept"
        );
        assert!(
            w2.to_vec_f64() == want.to_vec_f64(),
            "not the fold of the new eps"
        );
    }

    /// The fold's kernels run on rayon, and a thread waiting for them may
    /// be handed another forward through the same pair (a `par_iter` over
    /// pairs). Modelled without rayon's timing: the fold itself asks the
    /// same cache again on its own thread. Holding the lock while folding
    /// deadlocks here (seen: the 10 s timeout fires on the code that did).
    #[test]
    fn the_fold_runs_outside_the_lock() {
        use std::sync::{mpsc, Arc};
        use std::time::Duration;
        let mut rng = Rng::new(7);
        let w = Var::constant(Tensor::randn(&[4, 3, 3, 3], 0.0, 1.0, DType::F64, &mut rng));
        let bn = layers::BatchNorm2d::new(4);
        bn.to_dtype(DType::F64);
        let (w, bn) = (Arc::new(w), Arc::new(bn));
        let cache = Arc::new(FoldCache::default());
        let (done, finished) = mpsc::channel();
        {
            let (w, bn, cache) = (w.clone(), bn.clone(), cache.clone());
            std::thread::spawn(move || {
                let inner = |from: &[Tensor; 5], eps, axis| {
                    // The task handed over: another forward reaching this
                    // pair before the first fold is stored.
                    let again = cache.get(&w, &bn, 0);
                    let here = fold(from, eps, axis);
                    assert_eq!(again.0.to_vec_f64(), here.0.to_vec_f64());
                    here
                };
                let got = cache.get_with(&w, &bn, 0, inner);
                done.send(got).unwrap();
            });
        }
        let (weight, _) = finished
            .recv_timeout(Duration::from_secs(10))
            .expect("a fold that asks its own cache again did not finish in 10 s: the lock is held while folding");
        let (want, _) = cache.get(&w, &bn, 0);
        assert_eq!(weight.to_vec_f64(), want.to_vec_f64());
    }
}

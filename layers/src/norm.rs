//! Batch normalisation over the channels (dim 1) of `N×C×H×W`
//! (`BatchNorm2d`) or `N×C×D×H×W` (`BatchNorm3d`) input, as PyTorch's:
//! eps 1e-5, momentum 0.1, unbiased running variance, batch statistics in
//! training (updating the running ones), running statistics in evaluation.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use autograd::Var;
use tensor::{DType, Tensor};

use crate::module::{join, Buffer, Forward, Module};
use crate::parallel::{sync_batch_norm, sync_group};

/// Batch norm for inputs with `D` spatial dims.
pub struct BatchNorm<const D: usize> {
    pub weight: Var,
    pub bias: Var,
    pub running_mean: Buffer,
    pub running_var: Buffer,
    pub momentum: f64,
    pub eps: f64,
    training: AtomicBool,
    /// Held from reading the running statistics to writing them back, so
    /// that two training forwards through this module on different threads
    /// each apply their update instead of one overwriting the other. (The
    /// synchronised path takes none: its replicas are separate modules, and
    /// a lock across a collective could deadlock.)
    stats_update: Mutex<()>,
}

pub type BatchNorm2d = BatchNorm<2>;
pub type BatchNorm3d = BatchNorm<3>;

impl<const D: usize> BatchNorm<D> {
    /// Weight 1, bias 0, running mean 0, running variance 1; training mode.
    pub fn new(channels: usize) -> BatchNorm<D> {
        let c = [channels];
        BatchNorm {
            weight: Var::param(Tensor::ones(&c, DType::F32)),
            bias: Var::param(Tensor::zeros(&c, DType::F32)),
            running_mean: Buffer::new(Tensor::zeros(&c, DType::F32)),
            running_var: Buffer::new(Tensor::ones(&c, DType::F32)),
            momentum: 0.1,
            eps: 1e-5,
            training: AtomicBool::new(true),
            stats_update: Mutex::new(()),
        }
    }

    pub fn is_training(&self) -> bool {
        self.training.load(Ordering::Relaxed)
    }

    /// Normalise `x` (`N×C×…` with `D` spatial dims). In training mode the
    /// batch statistics are used and the running ones updated; the batch is
    /// that of every replica when this thread runs under
    /// [`with_sync_batch_norm`](crate::parallel::with_sync_batch_norm).
    pub fn forward(&self, x: &Var) -> Var {
        let shape = x.shape();
        assert_eq!(
            shape.len(),
            D + 2,
            "BatchNorm{D}d: expected a {}-D input, got shape {shape:?}",
            D + 2
        );
        let training = self.is_training();
        if let Some(comm) = sync_group().filter(|_| training) {
            let (y, (mean, var)) = sync_batch_norm(
                x,
                &self.weight,
                &self.bias,
                &self.running_mean.get(),
                &self.running_var.get(),
                self.momentum,
                self.eps,
                &comm,
            );
            self.running_mean.set(mean);
            self.running_var.set(var);
            return y;
        }
        if !training {
            let (y, _) = x.batch_norm(
                &self.weight,
                &self.bias,
                &self.running_mean.get(),
                &self.running_var.get(),
                false,
                self.momentum,
                self.eps,
            );
            return y;
        }
        let (y, stats) = x.batch_norm_training(&self.weight, &self.bias, self.eps);
        // Only the blend into the running statistics is under the lock, not
        // the kernel: a forward run as a rayon task that waited for the
        // kernel's own parallel work could be handed another forward
        // through this module on the same thread, which would then wait
        // for a lock its own thread holds.
        let _updating = self
            .stats_update
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let (mean, var) = stats.update_running(
            &self.running_mean.get(),
            &self.running_var.get(),
            self.momentum,
        );
        self.running_mean.set(mean);
        self.running_var.set(var);
        y
    }
}

impl<const D: usize> Module for BatchNorm<D> {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        f(&join(prefix, "weight"), &self.weight);
        f(&join(prefix, "bias"), &self.bias);
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        f(&join(prefix, "running_mean"), &self.running_mean);
        f(&join(prefix, "running_var"), &self.running_var);
    }
    fn set_training(&self, training: bool) {
        self.training.store(training, Ordering::Relaxed);
    }
}

impl<const D: usize> Forward for BatchNorm<D> {
    fn forward(&self, x: &Var) -> Var {
        BatchNorm::forward(self, x)
    }
}

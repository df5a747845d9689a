//! Synchronised batch norm: in training, the statistics of each channel
//! are those of the whole batch, all replicas' shares together, as
//! PyTorch's `SyncBatchNorm`. It is built from differentiable ops and the
//! differentiable all-reduce, two passes:
//! mean = Σx / M, var = Σ(x − mean)² / M (M values per channel over all
//! replicas), y = (x − mean) / √(var + eps) · weight + bias; the running
//! statistics blend in the batch's with its variance unbiased, as
//! `batch_norm` does.
//!
//! A replica turns it on for the batch-norm layers it runs on its thread
//! with [`with_sync_batch_norm`], as each process of PyTorch's DDP has its
//! default process group.

use std::cell::RefCell;
use std::sync::Arc;

use autograd::{Communicator, Var};
use tensor::{DType, Tensor};

thread_local! {
    static GROUP: RefCell<Option<Arc<dyn Communicator>>> = const { RefCell::new(None) };
}

/// Run `f` with the batch-norm layers that train on this thread
/// synchronising their statistics over `comm`.
pub fn with_sync_batch_norm<R>(comm: Arc<dyn Communicator>, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<Arc<dyn Communicator>>);
    impl Drop for Restore {
        fn drop(&mut self) {
            GROUP.with(|g| *g.borrow_mut() = self.0.take());
        }
    }
    let _restore = Restore(GROUP.with(|g| g.borrow_mut().replace(comm)));
    f()
}

/// The group batch norm synchronises over on this thread, if any.
pub fn sync_group() -> Option<Arc<dyn Communicator>> {
    GROUP.with(|g| g.borrow().clone())
}

/// Batch norm of `x` (`N×C×…`) in training mode with the statistics of all
/// replicas of `comm`; returns the output and the updated running mean and
/// variance. Every replica must call it alike (its shares may differ in
/// size along every dim but the channels).
#[allow(clippy::too_many_arguments)]
pub fn sync_batch_norm(
    x: &Var,
    weight: &Var,
    bias: &Var,
    running_mean: &Tensor,
    running_var: &Tensor,
    momentum: f64,
    eps: f64,
    comm: &Arc<dyn Communicator>,
) -> (Var, (Tensor, Tensor)) {
    let shape = x.shape();
    assert!(
        shape.len() >= 2,
        "sync_batch_norm: input of shape {shape:?} has no channel dim"
    );
    let c = shape[1];
    let dims: Vec<isize> = (0..shape.len() as isize).filter(|&d| d != 1).collect();
    let mut stat_shape = vec![1; shape.len()];
    stat_shape[1] = c;
    let local = (shape.iter().product::<usize>() / c.max(1)) as f64;
    let count = comm
        .all_reduce_sum(&Tensor::scalar(local, DType::F64))
        .item();
    assert!(
        count > 1.0,
        "sync_batch_norm: training needs more than one value per channel (got {count})"
    );
    let mean = x
        .sum(&dims, true)
        .all_reduce_sum(comm)
        .mul_scalar(1.0 / count);
    let centred = x.sub(&mean);
    let var = centred
        .square()
        .sum(&dims, true)
        .all_reduce_sum(comm)
        .mul_scalar(1.0 / count);
    let y = centred
        .div(&var.add_scalar(eps).sqrt())
        .mul(&weight.reshape(&stat_shape))
        .add(&bias.reshape(&stat_shape));
    let blend = |old: &Tensor, batch: &Var, scale: f64| {
        let v: Vec<f64> = old
            .to_vec_f64()
            .iter()
            .zip(batch.value().to_vec_f64())
            .map(|(o, b)| (1.0 - momentum) * o + momentum * b * scale)
            .collect();
        Tensor::from_vec(v, &[c]).to_dtype(old.dtype())
    };
    let running = (
        blend(running_mean, &mean, 1.0),
        blend(running_var, &var, count / (count - 1.0)),
    );
    (y, running)
}

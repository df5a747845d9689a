//! One replica's training step: the forward pass on its pair, the losses
//! of SPEC §4, and backward with the gradients averaged over the replicas;
//! whether the optimiser may step, decided alike on every replica.

use std::collections::BTreeMap;
use std::sync::Arc;

use autograd::{Communicator, Var};
use layers::parallel::{broadcast_buffers, with_sync_batch_norm, GradSync};
use layers::Module;
use tensor::{DType, Device, Tensor};

use crate::data::StereoSample;
use crate::evaluate::sample_images;
use crate::loss::{Loss, LossInputs};
use crate::model::DispSegNet;
use crate::Error;

/// What a step gives every replica: the loss and its terms, means over
/// the replicas' pairs, and a reason not to take the optimiser step.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutcome {
    pub loss: f64,
    pub terms: BTreeMap<String, f64>,
    pub problem: Option<String>,
}

/// Everything a replica steps with but its pair.
pub(super) struct Replica<'a> {
    pub model: &'a DispSegNet,
    /// The run's loss: its built-in terms and any extra ones.
    pub loss: &'a Loss,
    pub dtype: DType,
    /// Where the model is (the pair goes there).
    pub device: Device,
    pub comm: &'a Arc<dyn Communicator>,
    pub grads: &'a GradSync,
    pub sync_bn: bool,
}

pub(super) fn labels_tensor(s: &StereoSample, like: &Tensor) -> Option<Tensor> {
    s.labels.as_ref().map(|l| {
        let v: Vec<f32> = l.iter().map(|&x| x as f32).collect();
        Tensor::from_vec(v, &[1, s.height, s.width]).to_dtype(like.dtype())
    })
}

/// The first parameter whose gradient holds a NaN or an infinity. One
/// value comes back from the device: the sum of every gradient, which is
/// not finite whenever some value is not (and, rarely, when finite values
/// overflow); only then are the gradients searched one by one.
fn non_finite_grad(model: &DispSegNet) -> Option<String> {
    let mut probe: Option<Tensor> = None;
    model.visit_params("", &mut |_, p| {
        if let Some(g) = p.grad() {
            let s = g.sum_all();
            probe = Some(match probe.take() {
                Some(t) => t.add(&s),
                None => s,
            });
        }
    });
    if probe.is_none_or(|t| t.item().is_finite()) {
        return None;
    }
    let mut bad = None;
    model.visit_params("", &mut |name, p| {
        if bad.is_none()
            && p.grad()
                .is_some_and(|g| g.to_vec_f64().iter().any(|v| !v.is_finite()))
        {
            bad = Some(name.to_string());
        }
    });
    bad
}

impl Replica<'_> {
    /// Forward, loss and backward on `sample`, leaving on the model the
    /// gradients averaged over all replicas. Every replica of `comm` calls
    /// it at the same time. An error (the same on every replica:
    /// [`Error::SyncBnLabels`], or [`Error::Backward`]) means the step
    /// cannot be taken at all.
    pub fn step(&self, sample: &StereoSample) -> Result<StepOutcome, Error> {
        let world = self.comm.world_size();
        let (left, right) = sample_images(sample, self.dtype);
        let labels = labels_tensor(sample, &left).map(|l| l.to_device(self.device));
        let (left, right) = (left.to_device(self.device), right.to_device(self.device));
        let synced = self.sync_bn && world > 1;
        if synced {
            // The segmentation head's batch norms run backward (and their
            // all-reduces) only on replicas with labels.
            let with = self
                .comm
                .all_reduce_sum(&Tensor::scalar(labels.is_some() as u8 as f64, DType::F64))
                .item() as usize;
            if with != 0 && with != world {
                return Err(Error::SyncBnLabels { with, world });
            }
        } else {
            broadcast_buffers(self.model, self.comm.as_ref());
        }
        let inputs = LossInputs {
            labels,
            left: left.clone(),
            right: right.clone(),
        };
        // The running statistics before this batch (buffers are replaced,
        // never written in place, so these are copy-free snapshots): a
        // batch with a non-finite loss or gradient puts them back, so its
        // NaNs never reach a checkpoint.
        let buffers_before: Vec<Tensor> = self
            .model
            .named_buffers()
            .iter()
            .map(|(_, b)| b.get())
            .collect();
        let forward = || {
            let out = self
                .model
                .forward(&Var::constant(left), &Var::constant(right));
            self.loss.total(&out, &inputs)
        };
        let (total, terms) = if synced {
            with_sync_batch_norm(Arc::clone(self.comm), forward)
        } else {
            forward()
        };
        let mut values = terms.values();
        let mut loss = total.value().item();
        if world > 1 {
            // Means over the replicas; a term that is not finite on one
            // replica is not finite on all, so all skip alike.
            let mine: Vec<f64> = std::iter::once(loss)
                .chain(values.values().copied())
                .collect();
            let n = mine.len();
            let sum = self
                .comm
                .all_reduce_sum(&Tensor::from_vec(mine, &[n]))
                .to_vec_f64();
            loss = sum[0] / world as f64;
            for (v, s) in values.values_mut().zip(&sum[1..]) {
                *v = s / world as f64;
            }
        }
        let bad_term = values
            .iter()
            .find(|(_, v)| !v.is_finite())
            .map(|(n, _)| n.clone());
        let mut problem = match (&bad_term, loss.is_finite()) {
            (Some(t), _) => Some(format!("loss term '{t}' is {}", values[t])),
            (None, false) => Some(format!("total loss is {loss}")),
            _ => None,
        };
        if problem.is_none() {
            self.grads.backward(&total)?;
            // The averaged gradients are the same on every replica.
            problem =
                non_finite_grad(self.model).map(|p| format!("gradient of '{p}' is not finite"));
        }
        if problem.is_some() {
            for ((_, b), before) in self.model.named_buffers().iter().zip(buffers_before) {
                b.set(before);
            }
        }
        Ok(StepOutcome {
            loss,
            terms: values,
            problem,
        })
    }
}

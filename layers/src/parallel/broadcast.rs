//! Rank 0's state on every replica: parameters and buffers of a module
//! (a replica's first step, and each step's running statistics when batch
//! norm is not synchronised, as DDP's `broadcast_buffers`), and Adam's
//! step count and moments (a run resumed from a checkpoint).

use std::collections::BTreeMap;

use autograd::Communicator;
use tensor::{DType, Tensor};

use crate::module::Module;
use crate::optim::{Adam, AdamState};

/// Give every replica rank 0's parameters and buffers (the modules must
/// have the same tree on every replica).
pub fn broadcast_module(m: &dyn Module, comm: &dyn Communicator) {
    if comm.world_size() == 1 {
        return;
    }
    m.visit_params("", &mut |_, p| p.set_value(comm.broadcast(&p.value())));
    broadcast_buffers(m, comm);
}

/// Give every replica rank 0's buffers (batch-norm running statistics).
pub fn broadcast_buffers(m: &dyn Module, comm: &dyn Communicator) {
    if comm.world_size() > 1 {
        m.visit_buffers("", &mut |_, b| b.set(comm.broadcast(&b.get())));
    }
}

fn broadcast_count(n: u64, comm: &dyn Communicator) -> u64 {
    comm.broadcast(&Tensor::scalar(n as f64, DType::F64)).item() as u64
}

/// Give every replica rank 0's Adam state: its step count and, for each
/// parameter rank 0 has stepped, that parameter's step count and moments
/// (the optimisers must hold the same parameter names on every replica).
pub fn broadcast_adam(adam: &mut Adam, comm: &dyn Communicator) {
    if comm.world_size() == 1 {
        return;
    }
    let steps = broadcast_count(adam.steps(), comm);
    let mut state = BTreeMap::new();
    for (name, p) in adam.params() {
        let mine = adam.state().get(name);
        let has = broadcast_count(mine.is_some() as u64, comm) == 1;
        if !has {
            continue;
        }
        let zeros = p.value().zeros_like();
        let (m, v) = mine.map_or((&zeros, &zeros), |s| (&s.m, &s.v));
        let st = AdamState {
            step: broadcast_count(mine.map_or(0, |s| s.step), comm),
            m: comm.broadcast(m),
            v: comm.broadcast(v),
        };
        state.insert(name.clone(), st);
    }
    adam.restore(steps, state);
}

//! The `Communicator` trait: the collective operations through which the
//! replicas of data-parallel training exchange tensors (one replica per CPU
//! thread today, one per GPU through NCCL later). Every replica of a group
//! calls the same collectives, in the same order, with tensors of the same
//! shape and element type; a replica that calls none, or a different one,
//! leaves the others waiting.

use tensor::Tensor;

/// The collectives of one replica of a group (see the module docs).
pub trait Communicator: Send + Sync {
    /// This replica's index, `0..world_size()`.
    fn rank(&self) -> usize;

    /// How many replicas the group has.
    fn world_size(&self) -> usize;

    /// The element-wise sum of `t` over all replicas, identical to the bit
    /// on every replica (each element is summed in rank order 0, 1, …).
    fn all_reduce_sum(&self, t: &Tensor) -> Tensor;

    /// Rank 0's `t`, on every replica (the other ranks' `t` says the shape
    /// and element type they expect).
    fn broadcast(&self, t: &Tensor) -> Tensor;

    /// Returns once every replica has called it.
    fn barrier(&self);
}

/// The group of a single replica: every collective is the identity.
#[derive(Copy, Clone, Debug, Default)]
pub struct Solo;

impl Communicator for Solo {
    fn rank(&self) -> usize {
        0
    }
    fn world_size(&self) -> usize {
        1
    }
    fn all_reduce_sum(&self, t: &Tensor) -> Tensor {
        t.clone()
    }
    fn broadcast(&self, t: &Tensor) -> Tensor {
        t.clone()
    }
    fn barrier(&self) {}
}

//! Data-parallel training: one replica of the model per worker, each on
//! its own share of every batch; the replicas start from rank 0's weights
//! and take identical optimiser steps on gradients averaged over all of
//! them, so they stay identical. The collectives go through
//! [`autograd::Communicator`]; [`ThreadComm`] implements it for replicas on
//! CPU threads of one process.
//!
//! - [`broadcast`]: rank 0's parameters, buffers and Adam state to all.
//! - [`GradSync`]: gradients averaged in buckets, each reduced on a thread
//!   of its own as soon as backward has finished its gradients.
//! - [`sync_bn`]: batch norm with statistics over all replicas' batches.

pub mod broadcast;
pub mod grad_sync;
pub mod sync_bn;
pub mod threads;

pub use broadcast::{broadcast_adam, broadcast_buffers, broadcast_module};
pub use grad_sync::{GradSync, DEFAULT_BUCKET_BYTES};
pub use sync_bn::{sync_batch_norm, sync_group, with_sync_batch_norm};
pub use threads::{thread_group, ThreadComm};

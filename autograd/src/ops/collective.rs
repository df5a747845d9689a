//! The differentiable all-reduce: the sum of a value over the replicas of
//! a communicator (synchronised batch norm sums its statistics with it).

use std::sync::Arc;

use crate::comm::Communicator;
use crate::Var;

impl Var {
    /// The sum of this value over every replica of `comm`. Each replica's
    /// loss depends on every replica's input through the sum, so the
    /// gradient of a replica's input is the sum over replicas of the
    /// gradients of their outputs: the backward pass is an all-reduce too.
    /// Every replica must record it alike (all with or all without
    /// gradients), or the backward all-reduce waits for replicas that never
    /// come.
    pub fn all_reduce_sum(&self, comm: &Arc<dyn Communicator>) -> Var {
        let y = comm.all_reduce_sum(&self.value());
        let comm = Arc::clone(comm);
        let gcomm = Arc::clone(&comm);
        Var::from_op_with_graph(
            "all_reduce_sum",
            y,
            &[self],
            move |g| vec![Some(comm.all_reduce_sum(g))],
            move |g, _| vec![Some(g.all_reduce_sum(&gcomm))],
        )
    }
}

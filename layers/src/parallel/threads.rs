//! [`ThreadComm`]: the communicator of replicas that are threads of one
//! process. Each replica leaves its tensor in a shared slot; rank r sums
//! the r-th part of every element range over all slots in rank order, and
//! every replica assembles the parts, so the sum is the same to the bit on
//! every replica and the work is shared.
//!
//! A replica that drops its communicator (it finished, or it panicked)
//! leaves the group: a replica then waiting in a collective, or entering
//! one, panics saying so instead of waiting for ever.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use autograd::Communicator;
use tensor::{dispatch_dtype, Element, Tensor};

struct Gate {
    arrived: usize,
    generation: u64,
    /// The first replica that left the group.
    left: Option<usize>,
}

struct Group {
    world: usize,
    /// Each replica's input of the collective in progress.
    inputs: Vec<Mutex<Option<Tensor>>>,
    /// Each replica's share of an all-reduce result.
    parts: Vec<Mutex<Option<Tensor>>>,
    gate: Mutex<Gate>,
    opened: Condvar,
}

/// One replica's end of a group made by [`thread_group`].
pub struct ThreadComm {
    rank: usize,
    group: Arc<Group>,
}

/// A group of `world` replicas; give element r to the thread of rank r.
pub fn thread_group(world: usize) -> Vec<ThreadComm> {
    assert!(
        world > 0,
        "thread_group: a group needs at least one replica"
    );
    let slots = || (0..world).map(|_| Mutex::new(None)).collect();
    let group = Arc::new(Group {
        world,
        inputs: slots(),
        parts: slots(),
        gate: Mutex::new(Gate {
            arrived: 0,
            generation: 0,
            left: None,
        }),
        opened: Condvar::new(),
    });
    (0..world)
        .map(|rank| ThreadComm {
            rank,
            group: Arc::clone(&group),
        })
        .collect()
}

/// A lock that ignores poisoning: a panicking replica leaves the group
/// (see `Drop`), which is what the others are told about.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl ThreadComm {
    /// Wait until every replica has arrived here.
    fn wait(&self) {
        let g = &self.group;
        let mut gate = lock(&g.gate);
        let left = |gate: &Gate| {
            if let Some(r) = gate.left {
                panic!(
                    "replica {r} left the group while replica {} waits for it in a collective",
                    self.rank
                );
            }
        };
        left(&gate);
        gate.arrived += 1;
        if gate.arrived == g.world {
            gate.arrived = 0;
            gate.generation += 1;
            g.opened.notify_all();
            return;
        }
        let generation = gate.generation;
        while gate.generation == generation {
            left(&gate);
            gate = g.opened.wait(gate).unwrap_or_else(|e| e.into_inner());
        }
    }

    /// Every replica's input, after checking that they agree with `t`.
    fn inputs(&self, op: &str, t: &Tensor) -> Vec<Tensor> {
        let all: Vec<Tensor> = self
            .group
            .inputs
            .iter()
            .map(|s| lock(s).clone().expect("every replica has given its input"))
            .collect();
        for (r, x) in all.iter().enumerate() {
            assert!(
                x.shape() == t.shape() && x.dtype() == t.dtype(),
                "{op}: replica {r} gave {:?} {:?}, replica {} {:?} {:?}",
                x.dtype(),
                x.shape(),
                self.rank,
                t.dtype(),
                t.shape()
            );
        }
        all
    }
}

/// Element range `[lo, hi)` of rank `r`'s share of `n` elements.
fn share(n: usize, world: usize, r: usize) -> (usize, usize) {
    (n * r / world, n * (r + 1) / world)
}

fn sum_share<T: Element>(inputs: &[Tensor], lo: usize, hi: usize) -> Tensor {
    let mut acc = inputs[0].as_slice::<T>()[lo..hi].to_vec();
    for x in &inputs[1..] {
        for (a, &b) in acc.iter_mut().zip(&x.as_slice::<T>()[lo..hi]) {
            *a += b;
        }
    }
    Tensor::from_vec(acc, &[hi - lo])
}

fn assemble<T: Element>(parts: &[Mutex<Option<Tensor>>], shape: &[usize]) -> Tensor {
    let mut out: Vec<T> = Vec::with_capacity(shape.iter().product());
    for p in parts {
        let p = lock(p);
        out.extend_from_slice(p.as_ref().expect("every share is summed").as_slice::<T>());
    }
    Tensor::from_vec(out, shape)
}

impl Communicator for ThreadComm {
    fn rank(&self) -> usize {
        self.rank
    }

    fn world_size(&self) -> usize {
        self.group.world
    }

    fn all_reduce_sum(&self, t: &Tensor) -> Tensor {
        let g = &self.group;
        if g.world == 1 {
            return t.clone();
        }
        *lock(&g.inputs[self.rank]) = Some(t.clone());
        self.wait();
        let inputs = self.inputs("all_reduce_sum", t);
        let (lo, hi) = share(t.numel(), g.world, self.rank);
        let part = dispatch_dtype!(t.dtype(), T => sum_share::<T>(&inputs, lo, hi));
        *lock(&g.parts[self.rank]) = Some(part);
        drop(inputs);
        // Every share is summed, every input read.
        self.wait();
        *lock(&g.inputs[self.rank]) = None;
        // A replica writes its share again only after the next collective's
        // first wait, which needs everyone to have assembled this one.
        dispatch_dtype!(t.dtype(), T => assemble::<T>(&g.parts, t.shape()))
    }

    fn broadcast(&self, t: &Tensor) -> Tensor {
        let g = &self.group;
        if g.world == 1 {
            return t.clone();
        }
        if self.rank == 0 {
            *lock(&g.inputs[0]) = Some(t.clone());
        }
        self.wait();
        let root = lock(&g.inputs[0])
            .clone()
            .expect("rank 0 has given its tensor");
        assert!(
            root.shape() == t.shape() && root.dtype() == t.dtype(),
            "broadcast: rank 0 sent {:?} {:?}, replica {} expects {:?} {:?}",
            root.dtype(),
            root.shape(),
            self.rank,
            t.dtype(),
            t.shape()
        );
        self.wait();
        if self.rank == 0 {
            *lock(&g.inputs[0]) = None;
        }
        root
    }

    fn barrier(&self) {
        self.wait();
    }
}

impl Drop for ThreadComm {
    fn drop(&mut self) {
        let mut gate = lock(&self.group.gate);
        gate.left.get_or_insert(self.rank);
        self.group.opened.notify_all();
    }
}

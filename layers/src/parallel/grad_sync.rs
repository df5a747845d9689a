//! [`GradSync`]: after backward, every replica's gradients are replaced by
//! their mean over the replicas. The loss of each replica is a mean over
//! its share of the batch, so with equal shares the mean of the replicas'
//! gradients is the gradient of the whole batch's mean loss.
//!
//! Parameters are grouped into buckets of about `bucket_bytes`, the last
//! parameters first (backward reaches them first). A bucket is handed to a
//! thread of its own, which all-reduces it, as soon as backward has
//! finished the gradient of every parameter in it, while backward goes on
//! with the rest of the graph. That thread reduces the buckets in index
//! order whatever order they became ready in, so every replica runs the
//! same collectives in the same order even when their graphs differ.

use std::collections::{BTreeMap, HashMap};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Mutex;
use std::thread::JoinHandle;

use autograd::{BackwardError, Communicator, Var};
use tensor::{dispatch_dtype, Element, Tensor};

/// PyTorch's DDP uses 25 MiB buckets on GPUs; CPU replicas get smaller
/// ones (a bucket costs two thread rendezvous) so that reductions start
/// early in backward: the tiny preset's 1.2 MB of f32 parameters make 5.
pub const DEFAULT_BUCKET_BYTES: usize = 256 << 10;

/// The replica's side of gradient averaging; one per replica, each with a
/// communicator of its own group (used by nothing else: its collectives
/// run on another thread, concurrently with the caller's).
pub struct GradSync {
    params: Vec<Var>,
    /// Indices into `params`; every bucket holds one element type.
    buckets: Vec<Vec<usize>>,
    bucket_of: HashMap<u64, usize>,
    world: usize,
    reducer: Option<Reducer>,
}

struct Reducer {
    submit: Sender<(usize, Tensor)>,
    reduced: Mutex<Receiver<Tensor>>,
    thread: Option<JoinHandle<()>>,
}

impl GradSync {
    /// Average the gradients of `params` (the same list, in the same order,
    /// on every replica) over the replicas of `comm`. With one replica,
    /// `backward` is a plain backward pass.
    pub fn new(
        params: &[(String, Var)],
        comm: Box<dyn Communicator>,
        bucket_bytes: usize,
    ) -> GradSync {
        let mut seen = std::collections::HashSet::new();
        let params: Vec<Var> = params
            .iter()
            .map(|(_, p)| p.clone())
            .filter(|p| seen.insert(p.id()))
            .collect();
        let mut buckets: Vec<Vec<usize>> = Vec::new();
        let (mut bytes, mut dtype) = (0, None);
        for (i, p) in params.iter().enumerate().rev() {
            let v = p.value();
            let size = v.numel() * v.dtype().size_in_bytes();
            if buckets.is_empty() || bytes >= bucket_bytes || dtype != Some(v.dtype()) {
                buckets.push(Vec::new());
                bytes = 0;
                dtype = Some(v.dtype());
            }
            buckets.last_mut().expect("pushed above").push(i);
            bytes += size;
        }
        let bucket_of = buckets
            .iter()
            .enumerate()
            .flat_map(|(b, idx)| idx.iter().map(move |&i| (i, b)))
            .map(|(i, b)| (params[i].id(), b))
            .collect();
        let world = comm.world_size();
        let reducer = (world > 1).then(|| Reducer::start(comm, buckets.len()));
        GradSync {
            params,
            buckets,
            bucket_of,
            world,
            reducer,
        }
    }

    /// How many buckets the parameters make.
    pub fn num_buckets(&self) -> usize {
        self.buckets.len()
    }

    /// Back-propagate from the one-element `loss`, then leave on every
    /// parameter the mean of its gradient over the replicas (a replica
    /// without a gradient for it counts as zero; a parameter no replica
    /// has a gradient for keeps none). Gradients already accumulated count
    /// as part of this one. A loss that needs no gradient is an error
    /// before any all-reduce starts (every replica runs the same model, so
    /// every replica meets it).
    pub fn backward(&self, loss: &Var) -> Result<(), BackwardError> {
        let Some(reducer) = &self.reducer else {
            return loss.backward();
        };
        if !loss.requires_grad() {
            return Err(BackwardError::NeedsNoGradient);
        }
        let value = loss.value();
        assert_eq!(
            value.numel(),
            1,
            "GradSync::backward: the loss must be one value, not of shape {:?}",
            value.shape()
        );
        let mut missing: Vec<usize> = self.buckets.iter().map(Vec::len).collect();
        let mut submitted = vec![false; self.buckets.len()];
        let submit = |b: usize, submitted: &mut [bool]| {
            submitted[b] = true;
            reducer
                .submit
                .send((b, self.flatten(&self.buckets[b])))
                .expect("the gradient reducer thread is running");
        };
        loss.backward_with_hook(&value.ones_like(), &mut |leaf| {
            if let Some(&b) = self.bucket_of.get(&leaf.id()) {
                missing[b] -= 1;
                if missing[b] == 0 {
                    submit(b, &mut submitted);
                }
            }
        })?;
        // Buckets with a parameter that got no gradient on this replica.
        for b in 0..self.buckets.len() {
            if !submitted[b] {
                submit(b, &mut submitted);
            }
        }
        let reduced = reducer.reduced.lock().expect("reducer lock poisoned");
        for idx in &self.buckets {
            let sum = reduced
                .recv()
                .expect("the gradient reducer stopped: another replica failed");
            self.scatter(idx, &sum);
        }
        Ok(())
    }

    /// The bucket's gradients (zeros where there is none) end to end, then
    /// one flag per parameter: 1 where it has a gradient.
    fn flatten(&self, idx: &[usize]) -> Tensor {
        let dtype = self.params[idx[0]].value().dtype();
        dispatch_dtype!(dtype, T => flatten::<T>(&self.params, idx))
    }

    fn scatter(&self, idx: &[usize], sum: &Tensor) {
        let dtype = sum.dtype();
        dispatch_dtype!(dtype, T => scatter::<T>(&self.params, idx, sum, self.world))
    }
}

fn flatten<T: Element>(params: &[Var], idx: &[usize]) -> Tensor {
    let mut flat: Vec<T> = Vec::new();
    let mut flags = Vec::with_capacity(idx.len());
    for &i in idx {
        let p = &params[i];
        match p.grad() {
            Some(g) => {
                flat.extend_from_slice(g.to_dtype(T::DTYPE).as_slice::<T>());
                flags.push(T::one());
            }
            None => {
                flat.resize(flat.len() + p.value().numel(), T::zero());
                flags.push(T::zero());
            }
        }
    }
    flat.extend(flags);
    let n = flat.len();
    Tensor::from_vec(flat, &[n])
}

fn scatter<T: Element>(params: &[Var], idx: &[usize], sum: &Tensor, world: usize) {
    let sum = sum.as_slice::<T>();
    let flags = &sum[sum.len() - idx.len()..];
    let n = T::from_f64_lossy(world as f64);
    let mut at = 0;
    for (&i, &flag) in idx.iter().zip(flags) {
        let p = &params[i];
        let v = p.value();
        let len = v.numel();
        let grad = (flag > T::zero()).then(|| {
            let mean: Vec<T> = sum[at..at + len].iter().map(|&s| s / n).collect();
            Tensor::from_vec(mean, v.shape())
        });
        p.set_grad(grad);
        at += len;
    }
}

impl Reducer {
    fn start(comm: Box<dyn Communicator>, buckets: usize) -> Reducer {
        let (submit, submitted) = channel::<(usize, Tensor)>();
        let (done, reduced) = channel();
        let thread = std::thread::Builder::new()
            .name(format!("grad-reduce-{}", comm.rank()))
            .spawn(move || {
                // Buckets that became ready ahead of their turn.
                let mut early = BTreeMap::new();
                let mut next = 0;
                while let Ok((b, t)) = submitted.recv() {
                    early.insert(b, t);
                    while let Some(t) = early.remove(&next) {
                        if done.send(comm.all_reduce_sum(&t)).is_err() {
                            return;
                        }
                        next = (next + 1) % buckets;
                    }
                }
            })
            .expect("cannot start the gradient reducer thread");
        Reducer {
            submit,
            reduced: Mutex::new(reduced),
            thread: Some(thread),
        }
    }
}

impl Drop for Reducer {
    fn drop(&mut self) {
        // Closing the channel ends the thread; after a panic it may be
        // waiting on other replicas, so it is left to end with them.
        let (submit, _) = channel();
        drop(std::mem::replace(&mut self.submit, submit));
        if let Some(t) = self.thread.take() {
            if !std::thread::panicking() {
                let _ = t.join();
            }
        }
    }
}

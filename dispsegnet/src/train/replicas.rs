//! Data-parallel training on CPU threads (issue 10). `--replicas N` runs N
//! copies of the model: rank 0 driven by the caller (which also validates,
//! logs and writes the checkpoints, once), ranks 1..N on threads of their
//! own. Each step takes N consecutive pairs of the loader's sequence, pair
//! r to replica r, so the global batch is N pairs (the model trains on one
//! pair per replica; there is no batch that N could fail to divide). The
//! replicas start from rank 0's weights, buffers and Adam state (which may
//! come from a checkpoint of any replica count), average their gradients
//! (layers' `GradSync`) and each take the same Adam step, so they stay
//! identical and a checkpoint is a single-replica one. A run resumed with
//! N replicas goes on at pair step·N of the sequence: with the count it
//! was saved with, it sees what the uninterrupted run saw. Batch norm uses
//! each replica's own statistics, rank 0's running statistics given to all
//! before each step (as DDP's `broadcast_buffers`), unless `--sync-bn`.
//!
//! Each replica computes inside a rayon pool of its own share of the cores
//! (the global pool's size over N, at least 1), so N replicas with
//! parallel kernels use the cores once, not N times.

use std::sync::mpsc::{channel, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;

use anyhow::{anyhow, bail, Context, Result};
use autograd::{Communicator, Solo};
use layers::optim::{Adam, StepLr};
use layers::parallel::{
    broadcast_adam, broadcast_module, thread_group, GradSync, DEFAULT_BUCKET_BYTES,
};
use layers::Module;
use serde::{Deserialize, Serialize};
use tensor::{DType, Device};

use crate::data::StereoSample;
use crate::evaluate::{model_device, model_dtype};
use crate::loss::Loss;
use crate::model::DispSegNet;

use super::config::TrainConfig;
use super::step::{Replica, StepOutcome};

/// How a run is spread over replicas.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ParallelConfig {
    /// Replicas on CPU threads (`--replicas`).
    pub replicas: usize,
    /// Batch-norm statistics over all replicas' pairs (`--sync-bn`).
    pub sync_bn: bool,
}

impl Default for ParallelConfig {
    fn default() -> Self {
        ParallelConfig {
            replicas: 1,
            sync_bn: false,
        }
    }
}

/// The run's optimiser: Adam at `--lr`, halved every `--lr-halve-every`.
pub fn optimizer(cfg: &TrainConfig, model: &DispSegNet) -> Adam {
    let adam = Adam::new(model.named_params(), cfg.lr);
    if cfg.lr_halve_every > 0 {
        adam.with_schedule(StepLr {
            every: cfg.lr_halve_every,
            factor: 0.5,
        })
    } else {
        adam
    }
}

/// The threads each replica computes with: an equal share of the global
/// rayon pool, at least one.
pub fn default_threads(replicas: usize) -> usize {
    (rayon::current_num_threads() / replicas.max(1)).max(1)
}

/// Rank 0's side of a data-parallel run: its communicators and pool, and
/// the other replicas' threads.
pub struct Replicas {
    comm: Option<Arc<dyn Communicator>>,
    grads: Option<GradSync>,
    /// None where the global pool has the threads asked for.
    pool: Option<rayon::ThreadPool>,
    jobs: Vec<Sender<StereoSample>>,
    workers: Vec<JoinHandle<()>>,
    loss: Loss,
    dtype: DType,
    device: Device,
    sync_bn: bool,
}

fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start a replica's thread pool")
}

impl Replicas {
    /// Start `cfg.parallel.replicas` replicas of `model` (rank 0's, with
    /// `adam` its optimiser, both possibly resumed), each computing with
    /// `threads` threads (see [`default_threads`]) and training on `loss`;
    /// the others get rank 0's state before this returns.
    pub fn start(
        cfg: &TrainConfig,
        loss: &Loss,
        model: &DispSegNet,
        adam: &mut Adam,
        threads: usize,
    ) -> Result<Replicas> {
        let n = cfg.parallel.replicas;
        if n == 0 {
            bail!("--replicas 0: at least 1 replica");
        }
        let dtype = model_dtype(model);
        let device = model_device(model);
        if n > 1 && device != Device::Cpu {
            bail!("--replicas {n}: replicas run on CPU threads, the model is on {device}");
        }
        let sync_bn = cfg.parallel.sync_bn;
        let (comm, grad_comm, others): (Arc<dyn Communicator>, Box<dyn Communicator>, Vec<_>) =
            if n == 1 {
                (Arc::new(Solo), Box::new(Solo), Vec::new())
            } else {
                let mut comms = thread_group(n).into_iter();
                let mut grad_comms = thread_group(n).into_iter();
                (
                    Arc::new(comms.next().expect("rank 0")),
                    Box::new(grad_comms.next().expect("rank 0")),
                    comms.zip(grad_comms).collect(),
                )
            };
        let (mut jobs, mut workers) = (Vec::new(), Vec::new());
        for (rank, (comm, grad_comm)) in (1..).zip(others) {
            let (job, next) = channel::<StereoSample>();
            let pool = pool(threads)?;
            let (cfg, loss) = (cfg.clone(), loss.clone());
            let worker = std::thread::Builder::new()
                .name(format!("replica-{rank}"))
                .spawn(move || {
                    pool.install(move || {
                        let model = DispSegNet::new(cfg.model_config(), cfg.seed)
                            .expect("rank 0 built the same configuration");
                        model.to_dtype(dtype);
                        let mut adam = optimizer(&cfg, &model);
                        let comm: Arc<dyn Communicator> = Arc::new(comm);
                        broadcast_module(&model, comm.as_ref());
                        broadcast_adam(&mut adam, comm.as_ref());
                        let grads = GradSync::new(
                            &model.named_params(),
                            Box::new(grad_comm),
                            DEFAULT_BUCKET_BYTES,
                        );
                        model.train();
                        let replica = Replica {
                            model: &model,
                            loss: &loss,
                            dtype,
                            device: Device::Cpu,
                            comm: &comm,
                            grads: &grads,
                            sync_bn,
                        };
                        while let Ok(sample) = next.recv() {
                            // Rank 0 reports an error; it is the same here.
                            let Ok(outcome) = replica.step(&sample) else {
                                return;
                            };
                            if outcome.problem.is_none() {
                                adam.step();
                            }
                            adam.zero_grad();
                        }
                    })
                })
                .context("cannot start a replica thread")?;
            jobs.push(job);
            workers.push(worker);
        }
        broadcast_module(model, comm.as_ref());
        broadcast_adam(adam, comm.as_ref());
        let grads = GradSync::new(&model.named_params(), grad_comm, DEFAULT_BUCKET_BYTES);
        Ok(Replicas {
            comm: Some(comm),
            grads: Some(grads),
            pool: (threads != rayon::current_num_threads())
                .then(|| pool(threads))
                .transpose()?,
            jobs,
            workers,
            loss: loss.clone(),
            dtype,
            device,
            sync_bn,
        })
    }

    /// How many replicas there are: the pairs each step takes.
    pub fn count(&self) -> usize {
        self.jobs.len() + 1
    }

    /// One step: `samples[r]` on replica r (one pair per replica). Every
    /// replica is left with the averaged gradients; the others take their
    /// Adam step unless the outcome has a problem, and rank 0's is the
    /// caller's, on `model` (the one given to `start`).
    pub fn step(&self, model: &DispSegNet, samples: Vec<StereoSample>) -> Result<StepOutcome> {
        assert_eq!(
            samples.len(),
            self.count(),
            "Replicas::step: one pair per replica"
        );
        let mut samples = samples.into_iter();
        let mine = samples.next().expect("at least one replica");
        for (job, s) in self.jobs.iter().zip(samples) {
            job.send(s)
                .map_err(|_| anyhow!("a replica thread has stopped"))?;
        }
        let replica = Replica {
            model,
            loss: &self.loss,
            dtype: self.dtype,
            device: self.device,
            comm: self.comm.as_ref().expect("present until dropped"),
            grads: self.grads.as_ref().expect("present until dropped"),
            sync_bn: self.sync_bn,
        };
        let run = || replica.step(&mine);
        let outcome = match &self.pool {
            Some(p) => p.install(run),
            None => run(),
        };
        Ok(outcome?)
    }
}

impl Drop for Replicas {
    fn drop(&mut self) {
        // Closed job channels end the other replicas' loops; rank 0 leaves
        // its groups, so a replica still in a collective (after a failure
        // here) stops instead of waiting for ever.
        self.jobs.clear();
        self.grads = None;
        self.comm = None;
        if !std::thread::panicking() {
            for w in self.workers.drain(..) {
                let _ = w.join();
            }
        }
    }
}

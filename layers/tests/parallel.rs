//! Data parallelism on CPU threads: the in-process all-reduce and
//! broadcast, gradient averaging in buckets, and the algorithm's promise:
//! N replicas with a share each of a batch reach the weights one replica
//! reaches with the whole batch (batch norm synchronised).

use std::sync::Arc;

use autograd::{Communicator, Var};
use layers::parallel::{
    broadcast_adam, broadcast_module, thread_group, with_sync_batch_norm, GradSync, ThreadComm,
};
use layers::{impl_module, Adam, BatchNorm2d, Conv2d, Module};
use tensor::{DType, Rng, Tensor};

/// Run `f(rank, comm)` on one thread per replica; the results by rank.
fn on_replicas<R: Send>(world: usize, f: impl Fn(usize, ThreadComm) -> R + Sync) -> Vec<R> {
    std::thread::scope(|s| {
        let handles: Vec<_> = thread_group(world)
            .into_iter()
            .enumerate()
            .map(|(r, c)| {
                let f = &f;
                s.spawn(move || f(r, c))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

fn bits(t: &Tensor) -> Vec<u64> {
    t.to_vec_f64().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn all_reduce_sums_in_rank_order_identically_on_every_replica() {
    let world = 3;
    for dtype in [DType::F32, DType::F64] {
        for shape in [&[][..], &[1][..], &[2][..], &[5, 7][..]] {
            let input =
                |r: usize| Tensor::randn(shape, 0.0, 1e3, dtype, &mut Rng::new(r as u64 + 1));
            let runs: Vec<Vec<Tensor>> = (0..2)
                .map(|_| on_replicas(world, |r, c| c.all_reduce_sum(&input(r))))
                .collect();
            // Summed element by element as ((x0 + x1) + x2) in the element type.
            let expected = input(0).add(&input(1)).add(&input(2));
            for (run, results) in runs.iter().enumerate() {
                for (r, t) in results.iter().enumerate() {
                    assert_eq!(t.shape(), shape);
                    assert_eq!(t.dtype(), dtype);
                    assert_eq!(
                        bits(t),
                        bits(&expected),
                        "{dtype:?} {shape:?}: run {run}, replica {r}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_replica_that_leaves_stops_the_others_instead_of_hanging() {
    let results = on_replicas(2, |r, c| {
        if r == 1 {
            drop(c);
            return None;
        }
        let sum = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            c.all_reduce_sum(&Tensor::scalar(1.0, DType::F64))
        }));
        Some(sum.is_err())
    });
    assert_eq!(results[0], Some(true), "rank 0 must panic, not wait");
}

/// conv → batch norm → leaky ReLU → conv with a bias. (A bias before batch
/// norm would have a gradient of rounding noise only, which Adam scales up
/// to full steps.)
struct Net {
    conv1: Conv2d,
    bn: BatchNorm2d,
    conv2: Conv2d,
}
impl_module!(Net { conv1, bn, conv2 });

impl Net {
    fn new(seed: u64) -> Net {
        let mut rng = Rng::new(seed);
        let net = Net {
            conv1: Conv2d::new(2, 3, 3, 1, 1, 1, false, &mut rng),
            bn: BatchNorm2d::new(3),
            conv2: Conv2d::new(3, 2, 3, 1, 1, 1, true, &mut rng),
        };
        net.to_dtype(DType::F64);
        net
    }

    /// The mean over the batch (and every value) of the squared output
    /// minus a target.
    fn loss(&self, x: &Tensor, target: &Tensor) -> Var {
        let h = self
            .bn
            .forward(&self.conv1.forward(&Var::constant(x.clone())));
        let y = self.conv2.forward(&h.leaky_relu(0.1));
        y.sub(&Var::constant(target.clone())).square().mean_all()
    }
}

fn batch(seed: u64) -> (Tensor, Tensor) {
    let mut rng = Rng::new(seed);
    (
        Tensor::randn(&[2, 2, 5, 6], 0.0, 1.0, DType::F64, &mut rng),
        Tensor::randn(&[2, 2, 5, 6], 0.0, 1.0, DType::F64, &mut rng),
    )
}

/// Parameters and buffers, by name.
fn state(net: &Net) -> Vec<(String, Tensor)> {
    net.state_dict().into_iter().collect()
}

/// `steps` Adam steps of `world` replicas, replica r on samples
/// `r·(2/world)..` of each batch of 2, batch norm synchronised; tiny
/// buckets so that the gradients go in several. Each replica's final state.
fn train(world: usize, steps: u64, sync_bn: bool) -> Vec<Vec<(String, Tensor)>> {
    let grad_comms = std::sync::Mutex::new(
        thread_group(world)
            .into_iter()
            .map(Some)
            .collect::<Vec<_>>(),
    );
    on_replicas(world, |r, comm| {
        let grad_comm = grad_comms.lock().unwrap()[r].take().unwrap();
        let comm: Arc<dyn Communicator> = Arc::new(comm);
        // Different seeds: the broadcast makes them the same.
        let net = Net::new(10 + r as u64);
        let mut adam = Adam::new(net.named_params(), 0.05);
        broadcast_module(&net, comm.as_ref());
        broadcast_adam(&mut adam, comm.as_ref());
        let sync = GradSync::new(&net.named_params(), Box::new(grad_comm), 64);
        assert!(sync.num_buckets() > 1, "the test wants several buckets");
        for step in 0..steps {
            let (x, t) = batch(step);
            let share = 2 / world;
            let (x, t) = (x.narrow(0, r * share, share), t.narrow(0, r * share, share));
            let loss = if sync_bn {
                with_sync_batch_norm(Arc::clone(&comm), || net.loss(&x, &t))
            } else {
                net.loss(&x, &t)
            };
            sync.backward(&loss).unwrap();
            adam.step();
            adam.zero_grad();
        }
        state(&net)
    })
}

#[test]
fn two_replicas_with_a_share_each_match_one_with_the_whole_batch() {
    let one = &train(1, 4, false)[0];
    let two = train(2, 4, true);
    let mut worst: f64 = 0.0;
    for (name, t) in one {
        let (_, u) = two[0].iter().find(|(n, _)| n == name).unwrap();
        for (a, b) in t.to_vec_f64().iter().zip(u.to_vec_f64()) {
            let err = (a - b).abs() / a.abs().max(1e-3);
            worst = worst.max(err);
            assert!(err < 1e-12, "{name}: one replica {a}, two {b}");
        }
    }
    println!("largest relative difference: {worst:.2e}");
    // The replicas moved, and the same way as the single one.
    let start = state(&Net::new(10));
    assert!(start
        .iter()
        .zip(one)
        .any(|((_, a), (_, b))| bits(a) != bits(b)));
}

#[test]
fn replicas_stay_bit_identical_through_steps() {
    for sync_bn in [false, true] {
        let states = train(2, 3, sync_bn);
        for ((name, a), (_, b)) in states[0].iter().zip(&states[1]) {
            let is_running = name.contains("running");
            // Without sync BN each replica keeps its own running statistics.
            if sync_bn || !is_running {
                assert_eq!(bits(a), bits(b), "{name} (sync_bn {sync_bn})");
            }
        }
    }
}

#[test]
fn broadcast_gives_every_replica_rank_0s_weights_buffers_and_adam_state() {
    let states = on_replicas(3, |r, comm| {
        let net = Net::new(r as u64);
        net.bn
            .running_mean
            .set(Tensor::full(&[3], r as f64, DType::F64));
        let mut adam = Adam::new(net.named_params(), 0.01);
        if r == 0 {
            // Rank 0 has stepped (a resumed run); the others have not.
            let (x, t) = batch(0);
            net.loss(&x, &t).backward().unwrap();
            adam.step();
            adam.zero_grad();
        }
        broadcast_module(&net, &comm);
        broadcast_adam(&mut adam, &comm);
        let moments: Vec<(String, u64, Tensor, Tensor)> = adam
            .state()
            .iter()
            .map(|(n, s)| (n.clone(), s.step, s.m.clone(), s.v.clone()))
            .collect();
        (state(&net), adam.steps(), moments)
    });
    let (net0, steps0, moments0) = &states[0];
    assert_eq!(*steps0, 1);
    assert_eq!(moments0.len(), Net::new(0).named_params().len());
    for (net, steps, moments) in &states[1..] {
        for ((name, a), (_, b)) in net0.iter().zip(net) {
            assert_eq!(bits(a), bits(b), "{name}");
        }
        assert_eq!(steps, steps0);
        assert_eq!(moments.len(), moments0.len());
        for ((n0, s0, m0, v0), (n, s, m, v)) in moments0.iter().zip(moments) {
            assert_eq!((n0, s0), (n, s));
            assert_eq!((bits(m0), bits(v0)), (bits(m), bits(v)), "{n}");
        }
    }
}

#[test]
fn a_gradient_only_some_replicas_have_counts_as_zero_on_the_others() {
    let grads = on_replicas(2, |r, comm| {
        let used = Var::param(Tensor::from_vec(vec![1.0f64, 2.0], &[2]));
        let sometimes = Var::param(Tensor::from_vec(vec![3.0f64], &[1]));
        let never = Var::param(Tensor::from_vec(vec![4.0f64], &[1]));
        let params = [
            ("used".to_string(), used.clone()),
            ("sometimes".to_string(), sometimes.clone()),
            ("never".to_string(), never.clone()),
        ];
        let sync = GradSync::new(&params, Box::new(comm), 8);
        let scale = Var::constant(Tensor::scalar(r as f64 + 1.0, DType::F64));
        let mut loss = used.mul(&scale).sum_all();
        if r == 1 {
            loss = loss.add(&sometimes.mul_scalar(6.0).sum_all());
        }
        sync.backward(&loss).unwrap();
        (used.grad(), sometimes.grad(), never.grad())
    });
    for (used, sometimes, never) in grads {
        assert_eq!(used.unwrap().to_vec_f64(), [1.5, 1.5]);
        assert_eq!(sometimes.unwrap().to_vec_f64(), [3.0]);
        assert!(never.is_none());
    }
}

#[test]
fn the_all_reduce_op_sends_every_replicas_gradient_to_every_input() {
    let grads = on_replicas(2, |r, comm| {
        let comm: Arc<dyn Communicator> = Arc::new(comm);
        let x = Var::param(Tensor::from_vec(vec![1.0f64 + r as f64, -1.0], &[2]));
        let y = x.all_reduce_sum(&comm);
        assert_eq!(y.value().to_vec_f64(), [3.0, -2.0]);
        // Replica r's loss weighs the sum by c_r; d(Σ_r c_r·y)/dx_r = Σ_r c_r.
        let c = Tensor::from_vec(vec![1.0 + r as f64, 10.0 * (1.0 + r as f64)], &[2]);
        y.mul(&Var::constant(c)).sum_all().backward().unwrap();
        x.grad().unwrap().to_vec_f64()
    });
    for g in grads {
        assert_eq!(g, [3.0, 30.0]);
    }
}

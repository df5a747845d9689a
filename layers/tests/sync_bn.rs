//! Synchronised batch norm: alone it is `batch_norm` (values, running
//! statistics and gradients, f64) and passes gradcheck; over two replicas
//! with a share each it is `batch_norm` of the whole batch.

use std::sync::Arc;

use autograd::{gradcheck, Communicator, GradcheckOptions, Solo, Var};
use layers::parallel::{sync_batch_norm, thread_group, with_sync_batch_norm};
use layers::{BatchNorm2d, Module};
use tensor::{DType, Rng, Tensor};

const MOMENTUM: f64 = 0.1;
const EPS: f64 = 1e-5;

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.5, 2.0, DType::F64, &mut Rng::new(seed))
}

#[track_caller]
fn close(a: &Tensor, b: &Tensor, tol: f64, what: &str) -> f64 {
    assert_eq!(a.shape(), b.shape(), "{what}");
    let mut worst: f64 = 0.0;
    for (x, y) in a.to_vec_f64().iter().zip(b.to_vec_f64()) {
        let err = (x - y).abs() / (1.0 + y.abs());
        worst = worst.max(err);
        assert!(err <= tol, "{what}: {x} vs {y}");
    }
    worst
}

struct Case {
    x: Tensor,
    w: Tensor,
    b: Tensor,
    mean: Tensor,
    var: Tensor,
    /// Upstream gradient of the output.
    g: Tensor,
}

fn case(shape: &[usize], seed: u64) -> Case {
    let c = shape[1];
    Case {
        x: randn(shape, seed),
        w: randn(&[c], seed + 1),
        b: randn(&[c], seed + 2),
        mean: randn(&[c], seed + 3),
        var: randn(&[c], seed + 4).abs(),
        g: randn(shape, seed + 5),
    }
}

/// Output, running statistics, and gradients of input, weight and bias.
type Run = (Tensor, (Tensor, Tensor), Vec<Tensor>);

fn run(c: &Case, x: &Tensor, g: &Tensor, comm: Option<&Arc<dyn Communicator>>) -> Run {
    let (xv, wv, bv) = (
        Var::param(x.clone()),
        Var::param(c.w.clone()),
        Var::param(c.b.clone()),
    );
    let (y, running) = match comm {
        Some(comm) => sync_batch_norm(&xv, &wv, &bv, &c.mean, &c.var, MOMENTUM, EPS, comm),
        None => {
            let (y, r) = xv.batch_norm(&wv, &bv, &c.mean, &c.var, true, MOMENTUM, EPS);
            (y, r.unwrap())
        }
    };
    let value = y.value();
    y.backward_with(g).unwrap();
    let grads = [xv, wv, bv].iter().map(|v| v.grad().unwrap()).collect();
    (value, running, grads)
}

fn compare(a: &Run, b: &Run, tol: f64, what: &str) -> f64 {
    let mut worst = close(&a.0, &b.0, tol, &format!("{what}: output"));
    worst = worst.max(close(
        &a.1 .0,
        &b.1 .0,
        tol,
        &format!("{what}: running mean"),
    ));
    worst = worst.max(close(
        &a.1 .1,
        &b.1 .1,
        tol,
        &format!("{what}: running var"),
    ));
    for (i, (ga, gb)) in a.2.iter().zip(&b.2).enumerate() {
        worst = worst.max(close(ga, gb, tol, &format!("{what}: gradient {i}")));
    }
    worst
}

const SHAPES: [&[usize]; 4] = [
    &[2, 3, 4, 5],
    &[1, 2, 3, 3],
    &[4, 1, 1, 2],
    &[2, 3, 2, 3, 4],
];

#[test]
fn alone_it_is_batch_norm() {
    let solo: Arc<dyn Communicator> = Arc::new(Solo);
    for (i, shape) in SHAPES.iter().enumerate() {
        let c = case(shape, 10 * i as u64);
        let worst = compare(
            &run(&c, &c.x, &c.g, Some(&solo)),
            &run(&c, &c.x, &c.g, None),
            1e-12,
            &format!("{shape:?}"),
        );
        println!("{shape:?}: largest difference {worst:.1e}");
    }
}

#[test]
fn alone_it_passes_gradcheck() {
    let solo: Arc<dyn Communicator> = Arc::new(Solo);
    for (i, shape) in SHAPES.iter().enumerate() {
        let c = case(shape, 100 + i as u64);
        let f = |v: &[Var]| {
            let (y, _) =
                sync_batch_norm(&v[0], &v[1], &v[2], &c.mean, &c.var, MOMENTUM, EPS, &solo);
            // Weigh the outputs so that the gradient of x is not ~0.
            y.mul(&Var::constant(c.g.clone()))
        };
        gradcheck(
            f,
            &[c.x.clone(), c.w.clone(), c.b.clone()],
            &GradcheckOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{shape:?}: {e}"));
    }
}

#[test]
fn over_two_replicas_it_is_batch_norm_of_the_whole_batch() {
    for (i, shape) in [&[2, 3, 4, 5][..], &[3, 2, 3, 3][..], &[2, 2, 2, 3, 2][..]]
        .iter()
        .enumerate()
    {
        let c = case(shape, 1000 + 10 * i as u64);
        let whole = run(&c, &c.x, &c.g, None);
        // Unequal shares where the batch is odd: 1 + 2.
        let n = shape[0];
        let shares = [(0, n / 2), (n / 2, n - n / 2)];
        let parts: Vec<Run> = std::thread::scope(|s| {
            let handles: Vec<_> = thread_group(2)
                .into_iter()
                .zip(shares)
                .map(|(comm, (at, len))| {
                    let c = &c;
                    s.spawn(move || {
                        let comm: Arc<dyn Communicator> = Arc::new(comm);
                        run(
                            c,
                            &c.x.narrow(0, at, len),
                            &c.g.narrow(0, at, len),
                            Some(&comm),
                        )
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let what = format!("{shape:?}");
        let mut worst: f64 = 0.0;
        for (p, (at, len)) in parts.iter().zip(shares) {
            worst = worst.max(close(
                &p.0,
                &whole.0.narrow(0, at, len),
                1e-12,
                &format!("{what}: output"),
            ));
            worst = worst.max(close(
                &p.1 .0,
                &whole.1 .0,
                1e-12,
                &format!("{what}: running mean"),
            ));
            worst = worst.max(close(
                &p.1 .1,
                &whole.1 .1,
                1e-12,
                &format!("{what}: running var"),
            ));
            worst = worst.max(close(
                &p.2[0],
                &whole.2[0].narrow(0, at, len),
                1e-12,
                &format!("{what}: input gradient"),
            ));
        }
        // Each replica's weight and bias gradients are its share; their sum
        // is the whole batch's (GradSync sums, then divides by the replicas).
        for k in 1..3 {
            let sum = parts[0].2[k].add(&parts[1].2[k]);
            worst = worst.max(close(
                &sum,
                &whole.2[k],
                1e-12,
                &format!("{what}: parameter gradient {k}"),
            ));
        }
        println!("{what}: largest difference {worst:.1e}");
    }
}

#[test]
fn the_layer_synchronises_in_training_under_a_group() {
    let x = randn(&[2, 2, 3, 3], 7);
    let layer = || {
        let bn = BatchNorm2d::new(2);
        bn.to_dtype(DType::F64);
        bn
    };
    let reference = |x: &Tensor| {
        let bn = layer();
        let y = bn.forward(&Var::constant(x.clone())).value();
        (y, bn.running_mean.get(), bn.running_var.get())
    };
    let whole = reference(&x);
    std::thread::scope(|s| {
        for (r, comm) in thread_group(2).into_iter().enumerate() {
            let (x, whole) = (&x, &whole);
            s.spawn(move || {
                let comm: Arc<dyn Communicator> = Arc::new(comm);
                let share = x.narrow(0, r, 1);
                let bn = layer();
                let y = with_sync_batch_norm(Arc::clone(&comm), || {
                    bn.forward(&Var::constant(share.clone()))
                });
                close(&y.value(), &whole.0.narrow(0, r, 1), 1e-12, "output");
                close(&bn.running_mean.get(), &whole.1, 1e-12, "running mean");
                close(&bn.running_var.get(), &whole.2, 1e-12, "running var");
                // Not what this replica's statistics alone give.
                let own = reference(&share).0.sub(&y.value()).to_vec_f64();
                assert!(
                    own.iter().any(|d| d.abs() > 1e-3),
                    "the statistics were not shared"
                );
                // In evaluation: the running statistics, with or without a group.
                bn.eval();
                let eval = with_sync_batch_norm(comm, || bn.forward(&Var::constant(share.clone())));
                close(
                    &eval.value(),
                    &bn.forward(&Var::constant(share)).value(),
                    0.0,
                    "evaluation",
                );
            });
        }
    });
}

//! Inference folds each batch-norm into the convolution before it (under
//! `no_grad`, evaluation mode): the folded network must give the outputs of
//! the unfolded one, and follow a change of weights or statistics.

use autograd::{no_grad, Var};
use dispsegnet::model::{DispSegNet, Outputs, Preset};
use layers::Module;
use tensor::{DType, Rng, Tensor};

fn pair(rng: &mut Rng) -> (Var, Var) {
    let t = |rng: &mut Rng| Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F64, rng);
    (Var::constant(t(rng)), Var::constant(t(rng)))
}

fn views(o: &Outputs) -> Vec<(&'static str, Tensor)> {
    let mut v = Vec::new();
    for (side, o) in [("left", &o.left), ("right", &o.right)] {
        v.push((side, o.disp_init.value()));
        v.push((side, o.disp.value()));
        v.push((side, o.logits.value()));
        v.push((side, o.embedding.value()));
    }
    v
}

/// Largest difference relative to the largest value, over every output.
fn max_rel_diff(a: &Outputs, b: &Outputs) -> f64 {
    views(a)
        .iter()
        .zip(views(b))
        .map(|((_, x), (_, y))| {
            let (x, y) = (x.to_vec_f64(), y.to_vec_f64());
            let scale = y.iter().fold(1e-12_f64, |m, v| m.max(v.abs()));
            x.iter()
                .zip(&y)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
                / scale
        })
        .fold(0.0, f64::max)
}

/// The folded outputs (under `no_grad`) against the unfolded ones
/// (gradients enabled): equal within 1e-12, and not bit for bit, which
/// they would be had the folded path not run (folding rounds `W·s`).
#[track_caller]
fn assert_folded_matches(model: &DispSegNet, l: &Var, r: &Var, after: &str) -> Outputs {
    let unfolded = model.forward(l, r);
    let folded = no_grad(|| model.forward(l, r));
    let err = max_rel_diff(&folded, &unfolded);
    assert!(
        err < 1e-12,
        "{after}: folded outputs differ from the unfolded ones by {err:e}"
    );
    assert!(
        err > 0.0,
        "{after}: folded outputs equal the unfolded ones bit for bit: the folded path did not run"
    );
    folded
}

#[test]
fn folded_inference_equals_the_unfolded_network_and_follows_every_change() {
    let model = DispSegNet::preset(Preset::Tiny, 3);
    model.to_dtype(DType::F64);
    // Statistics other than the initial 0 and 1, so folding changes weights.
    let mut rng = Rng::new(9);
    for (name, b) in model.named_buffers() {
        let lo = if name.ends_with("running_var") {
            0.5
        } else {
            -0.5
        };
        b.set(Tensor::rand_uniform(
            b.get().shape(),
            lo,
            lo + 1.0,
            DType::F64,
            &mut rng,
        ));
    }
    model.eval();
    let (l, r) = pair(&mut rng);
    let mut before = assert_folded_matches(&model, &l, &r, "fresh");

    // One batch-norm's running mean and variance, γ and β, and a
    // convolution's weight, each changed after a folded call: the folded
    // path must follow (its cache is stale), and the change must show.
    let bn = "trunk.stem.bn";
    let buffers = model.named_buffers();
    let params = model.named_params();
    let buffer = |name: &str| {
        &buffers
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no buffer {name}"))
            .1
    };
    let param = |name: &str| {
        &params
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no parameter {name}"))
            .1
    };
    let changes: [(String, Box<dyn Fn()>); 5] = [
        (
            format!("{bn}.running_mean"),
            Box::new(|| {
                let m = buffer(&format!("{bn}.running_mean"));
                m.set(m.get().add_scalar(0.3));
            }),
        ),
        (
            format!("{bn}.running_var"),
            Box::new(|| {
                let v = buffer(&format!("{bn}.running_var"));
                v.set(v.get().mul_scalar(1.7));
            }),
        ),
        (
            format!("{bn}.weight"),
            Box::new(|| {
                let g = param(&format!("{bn}.weight"));
                g.set_value(g.value().mul_scalar(1.3));
            }),
        ),
        (
            format!("{bn}.bias"),
            Box::new(|| {
                let b = param(&format!("{bn}.bias"));
                b.set_value(b.value().add_scalar(0.25));
            }),
        ),
        (
            "trunk.stem.conv.weight".to_string(),
            Box::new(|| {
                let w = param("trunk.stem.conv.weight");
                w.set_value(w.value().mul_scalar(1.5));
            }),
        ),
    ];
    for (what, change) in &changes {
        change();
        let folded = assert_folded_matches(&model, &l, &r, &format!("after changing {what}"));
        assert!(
            max_rel_diff(&folded, &before) > 1e-6,
            "changing {what} did not change the folded outputs"
        );
        before = folded;
    }
}

/// Evaluation of several pairs in parallel through one network (as
/// `pairs.par_iter().map(predict)` does): the fold of a large weight runs
/// its own parallel kernels, and a thread waiting for them may be handed
/// another pair's forward, which reaches the same fold. Holding the
/// fold's lock while computing would deadlock that thread on itself.
/// On two threads rayon never does hand such a forward over (a thread
/// whose task was stolen has no other task left to give, and the thief
/// runs a leaf of the fold), so this passed on the code that held the
/// lock too; `model::fold`'s unit test `the_fold_runs_outside_the_lock`
/// makes the re-entry happen and failed there.
#[test]
fn parallel_evaluation_through_one_network_does_not_deadlock() {
    use rayon::prelude::*;
    use std::sync::mpsc;
    use std::time::Duration;

    // The fold of the largest weight goes through rayon (above 32,768
    // elements).
    let largest = DispSegNet::preset(Preset::Tiny, 3)
        .named_params()
        .iter()
        .map(|(_, p)| p.value().numel())
        .max()
        .unwrap();
    assert!(largest >= 36_864, "largest weight {largest}");
    let mut rng = Rng::new(4);
    let pairs: Vec<(Tensor, Tensor)> = (0..8)
        .map(|_| {
            let t =
                |rng: &mut Rng| Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F32, rng);
            (t(&mut rng), t(&mut rng))
        })
        .collect();
    let (done, finished) = mpsc::channel();
    std::thread::spawn(move || {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        // Each round with a fresh network: the first forwards compute the
        // folds.
        for seed in 0..3 {
            let model = DispSegNet::preset(Preset::Tiny, seed);
            model.eval();
            let disps: Vec<f64> = pool.install(|| {
                pairs
                    .par_iter()
                    .map(|(l, r)| {
                        let o = no_grad(|| {
                            model.forward(&Var::constant(l.clone()), &Var::constant(r.clone()))
                        });
                        o.left.disp.value().sum_all().item()
                    })
                    .collect()
            });
            assert_eq!(disps.len(), 8);
        }
        done.send(()).unwrap();
    });
    match finished.recv_timeout(Duration::from_secs(120)) {
        Ok(()) => {}
        Err(mpsc::RecvTimeoutError::Timeout) => {
            panic!("8 pairs evaluated in parallel on 2 threads did not finish in 120 s: deadlocked")
        }
        Err(mpsc::RecvTimeoutError::Disconnected) => panic!("the evaluation panicked"),
    }
}

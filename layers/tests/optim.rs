//! Adam: PyTorch's update (checked against a hand-written reference),
//! the step schedule, freezing, and parameters that need no gradient.

use autograd::Var;
use layers::{Adam, StepLr};
use tensor::{DType, Tensor};

fn param(values: &[f64]) -> Var {
    Var::param(Tensor::from_vec(values.to_vec(), &[values.len()]))
}

/// loss = Σ w·p² (gradient 2·w·p), so each element moves differently.
fn backward_quadratic(p: &Var, weights: &[f64]) {
    let w = Var::constant(Tensor::from_vec(weights.to_vec(), &[weights.len()]));
    p.mul(p).mul(&w).sum_all().backward().unwrap();
}

#[test]
fn adam_follows_the_reference_update() {
    let p = param(&[1.0, -2.0, 0.5]);
    let weights = [1.0, 0.5, 3.0];
    let mut opt = Adam::new(vec![("p".into(), p.clone())], 0.1);
    // The reference, in plain f64.
    let (mut x, mut m, mut v) = ([1.0, -2.0, 0.5f64], [0.0f64; 3], [0.0f64; 3]);
    for t in 1..=5 {
        opt.zero_grad();
        backward_quadratic(&p, &weights);
        opt.step();
        for i in 0..3 {
            let g = 2.0 * weights[i] * x[i];
            m[i] += (1.0 - 0.9) * (g - m[i]);
            v[i] = v[i] * 0.999 + (1.0 - 0.999) * g * g;
            let denom = v[i].sqrt() / (1.0 - 0.999f64.powi(t)).sqrt() + 1e-8;
            x[i] += -0.1 / (1.0 - 0.9f64.powi(t)) * m[i] / denom;
        }
        assert_eq!(p.value().to_vec_f64(), x, "step {t}");
    }
    assert_eq!(opt.steps(), 5);
    assert_eq!(opt.state()["p"].m.to_vec_f64(), m);
    assert_eq!(opt.state()["p"].v.to_vec_f64(), v);
}

#[test]
fn adam_keeps_f32_parameters_in_f32() {
    let p = Var::param(Tensor::from_vec(vec![1.0f32, 2.0], &[2]));
    let mut opt = Adam::new(vec![("p".into(), p.clone())], 0.01);
    p.mul(&p).sum_all().backward().unwrap();
    opt.step();
    assert_eq!(p.value().dtype(), DType::F32);
    assert_eq!(opt.state()["p"].m.dtype(), DType::F32);
    // The first step moves every element by about lr.
    let moved: Vec<f64> = p
        .value()
        .to_vec_f64()
        .iter()
        .zip([1.0, 2.0])
        .map(|(a, b)| b - a)
        .collect();
    assert!(moved.iter().all(|d| (d - 0.01).abs() < 1e-6), "{moved:?}");
}

#[test]
fn step_lr_halves_every_n_steps() {
    let s = StepLr {
        every: 3,
        factor: 0.5,
    };
    let rates: Vec<f64> = (0..8).map(|k| s.lr(1.0, k)).collect();
    assert_eq!(rates, [1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.25, 0.25]);

    let p = param(&[1.0]);
    let mut opt = Adam::new(vec![("p".into(), p.clone())], 0.2).with_schedule(s);
    let mut seen = Vec::new();
    for _ in 0..7 {
        seen.push(opt.lr());
        opt.zero_grad();
        backward_quadratic(&p, &[1.0]);
        opt.step();
    }
    assert_eq!(seen, [0.2, 0.2, 0.2, 0.1, 0.1, 0.1, 0.05]);
    opt.set_lr(1.0);
    assert_eq!(
        opt.lr(),
        0.25,
        "set_lr sets the base rate under the schedule"
    );
}

#[test]
fn frozen_subtrees_and_constants_are_skipped() {
    let names = [
        "trunk.stem.conv.weight",
        "trunk.layer1.0.a.conv.weight",
        "trunkx.w",
        "head.weight",
    ];
    let params: Vec<(String, Var)> = names
        .iter()
        .map(|n| (n.to_string(), param(&[1.0, 2.0])))
        .collect();
    let constant = Var::constant(Tensor::from_vec(vec![3.0f64], &[1]));
    let mut all = params.clone();
    all.push(("fixed".into(), constant.clone()));
    let mut opt = Adam::new(all, 0.1);
    opt.freeze("trunk");
    assert!(opt.is_frozen("trunk.stem.conv.weight"));
    assert!(
        !opt.is_frozen("trunkx.w"),
        "a prefix matches whole name components only"
    );

    let run = |opt: &mut Adam| {
        opt.zero_grad();
        // Gradients set by hand: a frozen parameter's loss needs no
        // gradient, so its backward would be an error.
        for (_, p) in &params {
            p.set_grad(Some(p.value().mul_scalar(2.0)));
        }
        constant.set_grad(Some(Tensor::from_vec(vec![1.0f64], &[1])));
        opt.step();
    };
    run(&mut opt);
    let moved = |p: &Var| p.value().to_vec_f64() != [1.0, 2.0];
    assert!(
        !moved(&params[0].1) && !moved(&params[1].1),
        "frozen trunk moved"
    );
    assert!(moved(&params[2].1) && moved(&params[3].1));
    assert_eq!(constant.value().to_vec_f64(), [3.0], "a constant moved");
    assert!(!opt.state().contains_key("trunk.stem.conv.weight"));

    // Unfreezing a parent releases a sub-tree frozen on its own.
    opt.freeze("trunk.layer1");
    opt.unfreeze("trunk");
    run(&mut opt);
    assert!(moved(&params[0].1) && moved(&params[1].1));
    // Each parameter counts its own steps, as PyTorch's state does.
    assert_eq!(opt.state()["trunk.stem.conv.weight"].step, 1);
    assert_eq!(opt.state()["head.weight"].step, 2);
}

#[test]
fn frozen_parameters_collect_no_gradient_and_ops_on_them_are_not_recorded() {
    let stem = param(&[1.0, 2.0]);
    let head = param(&[3.0, 4.0]);
    let fixed = Var::constant(Tensor::from_vec(vec![5.0f64, 6.0], &[2]));
    let mut opt = Adam::new(
        vec![
            ("stem.w".into(), stem.clone()),
            ("head.w".into(), head.clone()),
            ("fixed".into(), fixed.clone()),
        ],
        0.1,
    );
    let x = Var::constant(Tensor::from_vec(vec![1.0f64, -1.0], &[2]));
    let forward = || {
        let features = x.mul(&stem);
        (features.requires_grad(), features.mul(&head).sum_all())
    };

    opt.freeze("stem");
    let (recorded, loss) = forward();
    assert!(
        !recorded,
        "an op on a constant and a frozen parameter was recorded"
    );
    loss.backward().unwrap();
    assert!(stem.grad().is_none(), "a frozen parameter got a gradient");
    assert_eq!(head.grad().unwrap().to_vec_f64(), [1.0, -2.0]);

    // A loss of a fully frozen model needs no gradient: backward says so
    // instead of doing nothing.
    opt.freeze("");
    let (_, loss) = forward();
    assert_eq!(
        loss.backward(),
        Err(autograd::BackwardError::NeedsNoGradient)
    );
    let e = loss.backward().unwrap_err().to_string();
    assert!(
        e.contains("needs no gradient") && e.contains("frozen"),
        "{e}"
    );

    // Freezing everything and unfreezing it again leaves a constant as it was.
    opt.unfreeze("");
    assert!(stem.requires_grad() && head.requires_grad());
    assert!(!fixed.requires_grad(), "unfreeze made a constant trainable");
    opt.zero_grad();
    let (recorded, loss) = forward();
    assert!(recorded);
    loss.backward().unwrap();
    assert_eq!(stem.grad().unwrap().to_vec_f64(), [3.0, -4.0]);
}

#[test]
#[should_panic(expected = "only a leaf")]
fn only_leaves_can_be_frozen() {
    let p = param(&[1.0]);
    p.mul(&p).set_requires_grad(false);
}

#[test]
fn parameters_without_gradient_are_left_alone() {
    let a = param(&[1.0]);
    let b = param(&[1.0]);
    let mut opt = Adam::new(vec![("a".into(), a.clone()), ("b".into(), b.clone())], 0.1);
    backward_quadratic(&a, &[1.0]);
    opt.step();
    assert_ne!(a.value().to_vec_f64(), [1.0]);
    assert_eq!(b.value().to_vec_f64(), [1.0]);
    assert!(!opt.state().contains_key("b"));
    opt.zero_grad();
    assert!(a.grad().is_none());
}

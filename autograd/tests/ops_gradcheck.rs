//! Float64 gradcheck of every differentiable op of the tensor core, over
//! several shapes: broadcasting, size-1 and size-0 dims.

use autograd::{gradcheck, GradcheckOptions, Location, Var};
use tensor::{DType, PadMode, Rng, Tensor};

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.0, 1.0, DType::F64, &mut Rng::new(seed))
}

/// Values in [lo, hi): for ops defined on a half-line (log, sqrt, powf).
fn uniform(shape: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, lo, hi, DType::F64, &mut Rng::new(seed))
}

/// Values kept at least `gap` away from zero, so kinks (abs, leaky ReLU) are
/// not straddled by the finite differences.
fn away_from_zero(shape: &[usize], gap: f64, seed: u64) -> Tensor {
    let v: Vec<f64> = randn(shape, seed)
        .to_vec_f64()
        .into_iter()
        .map(|x| if x >= 0.0 { x + gap } else { x - gap })
        .collect();
    Tensor::from_vec(v, shape)
}

#[track_caller]
fn check(name: &str, f: impl Fn(&[Var]) -> Var, inputs: &[Tensor]) {
    if let Err(e) = gradcheck(f, inputs, &GradcheckOptions::default()) {
        panic!("{name}: {e}");
    }
}

/// Shapes for binary ops: (lhs, rhs) pairs that broadcast.
const BINARY_SHAPES: &[(&[usize], &[usize])] = &[
    (&[3, 4], &[3, 4]),
    (&[2, 3, 4], &[4]),
    (&[2, 1, 4], &[3, 1]),
    (&[1], &[2, 3]),
    (&[2, 0, 3], &[3]),
    (&[], &[2, 2]),
];

#[test]
fn binary_arithmetic_with_broadcasting() {
    for (i, (a, b)) in BINARY_SHAPES.iter().enumerate() {
        let (x, y) = (randn(a, i as u64), randn(b, 100 + i as u64));
        check("add", |v| v[0].add(&v[1]), &[x.clone(), y.clone()]);
        check("sub", |v| v[0].sub(&v[1]), &[x.clone(), y.clone()]);
        check("mul", |v| v[0].mul(&v[1]), &[x.clone(), y.clone()]);
        let denom = uniform(b, 0.5, 2.0, 200 + i as u64);
        check("div", |v| v[0].div(&v[1]), &[x.clone(), denom]);
        check("operators", |v| &(&v[0] * &v[1]) - &(&v[1] + 2.0), &[x, y]);
    }
}

#[test]
fn maximum_minimum_and_where() {
    for (i, (a, b)) in BINARY_SHAPES.iter().enumerate() {
        // Distinct values on each side so no tie sits within eps.
        let x = randn(a, i as u64);
        let y = randn(b, 50 + i as u64).add_scalar(0.3);
        check("maximum", |v| v[0].maximum(&v[1]), &[x.clone(), y.clone()]);
        check("minimum", |v| v[0].minimum(&v[1]), &[x.clone(), y.clone()]);
    }
    // Exact ties: the function is not differentiable there, and central
    // differences give each side half the gradient (PyTorch's rule too).
    let x = Tensor::from_vec(vec![0.5f64, -1.0, 2.0, 0.25, 0.0, 3.0], &[2, 3]);
    let y = Tensor::from_vec(vec![0.5f64, -1.0, 1.0, 0.25, 0.5, 3.0], &[2, 3]);
    check(
        "maximum at ties",
        |v| v[0].maximum(&v[1]),
        &[x.clone(), y.clone()],
    );
    check("minimum at ties", |v| v[0].minimum(&v[1]), &[x, y]);
    let x = randn(&[3, 4], 1);
    let y = randn(&[4], 2);
    let cond = x.gt(&Tensor::zeros(&[1], DType::F64));
    check("where", |v| Var::where_cond(&cond, &v[0], &v[1]), &[x, y]);
}

#[test]
fn unary_ops() {
    for (i, shape) in [&[5][..], &[2, 3, 4], &[1, 1], &[0, 3], &[]]
        .iter()
        .enumerate()
    {
        let s = i as u64;
        let x = randn(shape, s);
        let pos = uniform(shape, 0.3, 3.0, 10 + s);
        let kinked = away_from_zero(shape, 0.01, 20 + s);
        check("neg", |v| v[0].neg(), std::slice::from_ref(&x));
        check("exp", |v| v[0].exp(), std::slice::from_ref(&x));
        check("log", |v| v[0].log(), std::slice::from_ref(&pos));
        check("sqrt", |v| v[0].sqrt(), std::slice::from_ref(&pos));
        check("powf", |v| v[0].powf(1.7), std::slice::from_ref(&pos));
        check("powf negative exponent", |v| v[0].powf(-0.5), &[pos]);
        check("square", |v| v[0].square(), std::slice::from_ref(&x));
        check("abs", |v| v[0].abs(), std::slice::from_ref(&kinked));
        check(
            "leaky_relu",
            |v| v[0].leaky_relu(0.2),
            std::slice::from_ref(&kinked),
        );
        check(
            "leaky_relu with a negative slope",
            |v| v[0].leaky_relu(-0.3),
            std::slice::from_ref(&kinked),
        );
        check(
            "affine",
            |v| v[0].affine(-1.5, 0.25),
            std::slice::from_ref(&x),
        );
        check(
            "add_scalar",
            |v| v[0].add_scalar(3.0),
            std::slice::from_ref(&x),
        );
        check(
            "mul_scalar",
            |v| v[0].mul_scalar(-2.0),
            std::slice::from_ref(&x),
        );
        // Clamp bounds away from the sampled values: |x| ≥ 0.01 around 0.
        check(
            "clamp",
            |v| v[0].clamp(-0.005, 0.005),
            std::slice::from_ref(&kinked),
        );
        check("clamp wide", |v| v[0].clamp(-1e9, 1e9), &[x]);
    }
}

#[test]
fn reductions() {
    let x = randn(&[2, 3, 4], 7);
    for dims in [&[0isize][..], &[1], &[-1], &[0, 2], &[]] {
        for keepdim in [false, true] {
            check("sum", |v| v[0].sum(dims, keepdim), std::slice::from_ref(&x));
            check(
                "mean",
                |v| v[0].mean(dims, keepdim),
                std::slice::from_ref(&x),
            );
            check("max", |v| v[0].max(dims, keepdim), std::slice::from_ref(&x));
            check("min", |v| v[0].min(dims, keepdim), std::slice::from_ref(&x));
        }
    }
    check("sum_all", |v| v[0].sum_all(), std::slice::from_ref(&x));
    check("mean_all", |v| v[0].mean_all(), &[x]);
    // Size-1 and size-0 dims.
    check(
        "sum size-1",
        |v| v[0].sum(&[1], false),
        &[randn(&[3, 1, 2], 8)],
    );
    check("sum size-0", |v| v[0].sum(&[0], true), &[randn(&[0, 2], 9)]);
    check(
        "max size-1",
        |v| v[0].max(&[1], true),
        &[randn(&[3, 1], 10)],
    );
}

#[test]
fn max_splits_ties_evenly() {
    // Where two elements share the maximum, each gets half the gradient
    // (the subgradient PyTorch's amax uses).
    let x = Var::param(Tensor::from_vec(vec![1.0f64, 3.0, 3.0, 0.0], &[4]));
    x.max(&[0], false).backward().unwrap();
    assert_eq!(x.grad().unwrap().to_vec::<f64>(), vec![0.0, 0.5, 0.5, 0.0]);
}

#[test]
fn matmul_plain_and_batched() {
    let cases: &[(&[usize], &[usize])] = &[
        (&[3, 4], &[4, 5]),
        (&[2, 3, 4], &[4, 2]),
        (&[2, 1, 3, 4], &[3, 4, 2]),
        (&[1, 4], &[4, 1]),
        (&[0, 4], &[4, 3]),
        (&[3, 0], &[0, 2]),
    ];
    for (i, (a, b)) in cases.iter().enumerate() {
        let s = i as u64;
        check(
            "matmul",
            |v| v[0].matmul(&v[1]),
            &[randn(a, s), randn(b, 30 + s)],
        );
    }
}

#[test]
fn shape_ops() {
    let x = randn(&[2, 3, 4], 11);
    check(
        "reshape",
        |v| v[0].reshape(&[4, 6]),
        std::slice::from_ref(&x),
    );
    check(
        "reshape_infer",
        |v| v[0].reshape_infer(&[-1, 2]),
        std::slice::from_ref(&x),
    );
    check(
        "permute",
        |v| v[0].permute(&[2, 0, 1]),
        std::slice::from_ref(&x),
    );
    check(
        "transpose",
        |v| v[0].transpose(0, -1),
        std::slice::from_ref(&x),
    );
    check("unsqueeze", |v| v[0].unsqueeze(1), std::slice::from_ref(&x));
    check("squeeze", |v| v[0].squeeze(0), &[randn(&[1, 3], 12)]);
    check("narrow", |v| v[0].narrow(2, 1, 2), std::slice::from_ref(&x));
    check(
        "narrow empty",
        |v| v[0].narrow(1, 3, 0),
        std::slice::from_ref(&x),
    );
    check(
        "index_select",
        |v| v[0].index_select(1, &[2, 0, 2]),
        std::slice::from_ref(&x),
    );
    check("flip", |v| v[0].flip(&[0, 2]), std::slice::from_ref(&x));
    check(
        "broadcast_to",
        |v| v[0].broadcast_to(&[2, 3, 4]),
        &[randn(&[3, 1], 13)],
    );
    let y = randn(&[2, 2, 4], 14);
    check("cat", |v| Var::cat(&[&v[0], &v[1]], 1), &[x.clone(), y]);
    check(
        "cat with empty",
        |v| Var::cat(&[&v[0], &v[1]], 0),
        &[x.clone(), randn(&[0, 3, 4], 15)],
    );
    check(
        "stack",
        |v| Var::stack(&[&v[0], &v[1]], 1),
        &[x.clone(), randn(&[2, 3, 4], 16)],
    );
    for mode in [PadMode::Zeros, PadMode::Replicate] {
        check(
            "pad",
            |v| v[0].pad(&[(0, 0), (1, 2), (3, 0)], mode),
            std::slice::from_ref(&x),
        );
    }
}

#[test]
fn softmax_family_and_cross_entropy() {
    let x = randn(&[2, 5, 3], 17);
    for dim in [0isize, 1, -1] {
        check("softmax", |v| v[0].softmax(dim), std::slice::from_ref(&x));
        check(
            "log_softmax",
            |v| v[0].log_softmax(dim),
            std::slice::from_ref(&x),
        );
    }
    check("softmax size-1", |v| v[0].softmax(1), &[randn(&[3, 1], 18)]);
    let logits = randn(&[2, 4, 3, 2], 19);
    // Labels 0..3, one pixel ignored (255).
    let mut labels: Vec<f64> = (0..12).map(|i| (i % 4) as f64).collect();
    labels[5] = 255.0;
    let labels = Tensor::from_vec(labels, &[2, 3, 2]);
    check(
        "cross_entropy",
        |v| v[0].cross_entropy(&labels, 255),
        &[logits],
    );
}

#[test]
fn value_used_twice_accumulates() {
    let x = randn(&[3], 20);
    check("reuse", |v| v[0].mul(&v[0]).add(&v[0].exp()), &[x]);
}

/// An op whose backward rule is deliberately wrong: y = x², with the rule
/// returning x instead of 2x. Gradcheck must catch it and name the input.
fn square_with_wrong_backward(x: &Var) -> Var {
    let saved = x.value();
    Var::from_op("wrong_square", x.value().square(), &[x], move |g| {
        vec![Some(g.mul(&saved))]
    })
}

#[test]
fn wrong_backward_rule_is_caught() {
    let x = uniform(&[2, 3], 0.5, 1.5, 21);
    let err = gradcheck(
        |v| square_with_wrong_backward(&v[0]),
        std::slice::from_ref(&x),
        &GradcheckOptions::default(),
    )
    .expect_err("a wrong rule must fail gradcheck");
    let input = &err.report().expect("a mismatch").inputs[0];
    assert!(!input.passed());
    // Half the gradient everywhere: the ratio says so.
    assert_eq!(
        input.verdict,
        autograd::Verdict::Fail("consistent ratio 0.5000 over 6 elements".into()),
        "{err}"
    );
    assert_eq!((input.name.as_str(), input.checked), ("input 0", 6));
    let Some((Location::Element { input: at, output }, c)) = &input.worst else {
        panic!("full mode names the worst element: {err}");
    };
    // The Jacobian is diagonal; at the worst entry the analytic value is x
    // and the numeric one 2x.
    assert_eq!(at, output);
    assert!((c.numeric - 2.0 * c.analytic).abs() < 1e-6, "{err}");
    assert!(err.to_string().contains("input 0"), "{err}");

    let err = gradcheck(
        |v| square_with_wrong_backward(&v[0]),
        &[x],
        &GradcheckOptions::fast(),
    )
    .expect_err("fast mode must catch it too");
    let input = &err.report().expect("a mismatch").inputs[0];
    assert_eq!(input.projections.len(), 3);
    assert!(matches!(input.worst, Some((Location::Projection(_), _))));
}

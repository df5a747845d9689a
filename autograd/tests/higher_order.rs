//! Gradients of gradients through `grad_vars`: the graph stays in place
//! for a later backward (a gradient penalty), an op without a
//! graph-building rule is named, and gradgradcheck fails a wrong
//! second-order rule.

use autograd::{
    grad_vars, gradgradcheck_named, GradError, GradcheckOptions, GradgradcheckError, Var,
};
use tensor::{DType, Rng, Tensor};

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.0, 1.0, DType::F64, &mut Rng::new(seed))
}

fn ones_like(v: &Var) -> Var {
    Var::constant(v.value().ones_like())
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() < 1e-10 * (1.0 + y.abs()))
}

#[test]
fn a_gradient_penalty_backpropagates_through_the_retained_graph() {
    // L = Σ x³·w, penalty P = Σ (∂L/∂x)² = Σ 9x⁴w²;
    // ∂(L + P)/∂x = 3x²w + 36x³w², ∂(L + P)/∂w = x³ + 18x⁴w.
    let (xs, ws) = (vec![0.5f64, -1.5, 2.0], vec![1.0f64, 0.5, -2.0]);
    let x = Var::param(Tensor::from_vec(xs.clone(), &[3]));
    let w = Var::param(Tensor::from_vec(ws.clone(), &[3]));
    let loss = x.powf(3.0).mul(&w).sum_all();
    let gx = grad_vars(&loss, &ones_like(&loss), &[&x], true).unwrap()[0]
        .clone()
        .unwrap();
    assert!(x.grad().is_none(), "grad_vars touched a grad field");
    let total = loss.add(&gx.square().sum_all());
    total.backward().unwrap();
    let want_x: Vec<f64> = xs
        .iter()
        .zip(&ws)
        .map(|(x, w)| 3.0 * x * x * w + 36.0 * x.powi(3) * w * w)
        .collect();
    let want_w: Vec<f64> = xs
        .iter()
        .zip(&ws)
        .map(|(x, w)| x.powi(3) + 18.0 * x.powi(4) * w)
        .collect();
    assert!(close(&x.grad().unwrap().to_vec_f64(), &want_x));
    assert!(close(&w.grad().unwrap().to_vec_f64(), &want_w));
}

#[test]
fn third_derivatives_of_a_convolution_chain() {
    // f(x) = Σ conv(x, w)³ is cubic in x: its third derivative along u,
    // d³/dt³ f(x + t·u) = 6·Σ conv(u, w)³, does not depend on x.
    let x = Var::param(randn(&[1, 1, 4, 4], 1));
    let w = Var::constant(randn(&[2, 1, 3, 3], 2));
    let u = Var::constant(randn(&[1, 1, 4, 4], 3));
    let conv = |x: &Var| x.conv2d(&w, None, [1, 1], [1, 1], [1, 1]);
    let f = conv(&x).powf(3.0).sum_all();
    let d1 = grad_vars(&f, &ones_like(&f), &[&x], true).unwrap()[0]
        .clone()
        .unwrap();
    let d1u = d1.mul(&u).sum_all();
    let d2 = grad_vars(&d1u, &ones_like(&d1u), &[&x], true).unwrap()[0]
        .clone()
        .unwrap();
    let d2uu = d2.mul(&u).sum_all();
    let d3 = grad_vars(&d2uu, &ones_like(&d2uu), &[&x], false).unwrap()[0]
        .clone()
        .unwrap();
    let third = d3.mul(&u).sum_all().value().to_vec_f64()[0];
    let want = conv(&u).powf(3.0).sum_all().value().to_vec_f64()[0] * 6.0;
    assert!(
        (third - want).abs() < 1e-9 * want.abs().max(1.0),
        "{third} vs {want}"
    );
}

/// `x²` as a closure-only op: a tensor backward, no graph-building one.
fn closure_only_square(x: &Var) -> Var {
    let xv = x.value();
    Var::from_op("closure_only_square", xv.square(), &[x], move |g| {
        vec![Some(g.mul(&xv).mul_scalar(2.0))]
    })
}

#[test]
fn a_closure_only_op_names_itself_when_asked_for_a_graph() {
    let x = Var::param(randn(&[3], 4));
    let y = closure_only_square(&x).exp().sum_all();
    let Err(err) = grad_vars(&y, &ones_like(&y), &[&x], true) else {
        panic!("a graph through a closure-only op");
    };
    assert_eq!(
        err,
        GradError::NoGraphBackward {
            op: "closure_only_square"
        }
    );
    let message = err.to_string();
    assert!(message.contains("'closure_only_square'"), "{message}");
    assert!(message.contains("Var::from_op_differentiable"), "{message}");
    // Its first order still works, by the tensor rule.
    let g = grad_vars(&y, &ones_like(&y), &[&x], false).unwrap();
    assert!(g[0].is_some());
    // gradgradcheck says the same, naming it.
    let e = gradgradcheck_named(
        |v| closure_only_square(&v[0]),
        &[("x", randn(&[3], 5))],
        &GradcheckOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            GradgradcheckError::Grad(GradError::NoGraphBackward {
                op: "closure_only_square"
            })
        ),
        "{e}"
    );
}

#[test]
fn only_ops_on_a_path_to_the_inputs_are_asked_for_their_rules() {
    // The closure-only op feeds the output but not through `b`.
    let (a, b) = (Var::param(randn(&[3], 6)), Var::param(randn(&[3], 7)));
    let y = closure_only_square(&a).add(&b.square()).sum_all();
    let gb = grad_vars(&y, &ones_like(&y), &[&b], true).unwrap()[0]
        .clone()
        .unwrap();
    let want: Vec<f64> = b.value().to_vec_f64().iter().map(|v| 2.0 * v).collect();
    assert!(close(&gb.value().to_vec_f64(), &want));
}

#[test]
fn a_graph_freed_by_a_first_order_backward_is_an_error() {
    let x = Var::param(randn(&[3], 8));
    let y = x.exp().sum_all();
    y.backward().unwrap();
    let Err(err) = grad_vars(&y, &ones_like(&y), &[&x], true) else {
        panic!("a graph through a freed graph");
    };
    assert_eq!(err, GradError::Freed);
}

#[test]
fn gradgradcheck_fails_when_the_two_rules_disagree() {
    // A graph-building rule whose value is 3x² + 0.001 against the tensor
    // rule's 3x².
    let cube_off = |x: &Var| {
        let xv = x.value();
        let xs = xv.clone();
        Var::from_op_with_graph(
            "cube_off",
            xv.powf(3.0),
            &[x],
            move |g| vec![Some(g.mul(&xv.square()).mul_scalar(3.0))],
            move |g, n| {
                let x = n.input(0, &xs);
                vec![Some(g.mul(&x.square().mul_scalar(3.0).add_scalar(1e-3)))]
            },
        )
    };
    let e = gradgradcheck_named(
        |v| cube_off(&v[0]),
        &[("x", randn(&[4], 9))],
        &GradcheckOptions::default(),
    )
    .unwrap_err();
    println!("{e}");
    assert!(
        matches!(&e, GradgradcheckError::PathsDisagree { input, .. } if input == "x"),
        "{e}"
    );
}

/// Mutation 1: `x³` whose graph-building rule `3g·x²` computes `x²` by an
/// op whose own gradient is 1 % too large (2.02·x): the gradient's value
/// is right, its derivative in x is not.
fn cube_with_wrong_second_order(x: &Var) -> Var {
    let xv = x.value();
    let xs = xv.clone();
    Var::from_op_with_graph(
        "cube",
        xv.powf(3.0),
        &[x],
        move |g| vec![Some(g.mul(&xv.square()).mul_scalar(3.0))],
        move |g, n| {
            let x = n.input(0, &xs);
            let xv = x.value();
            let x2 = Var::from_op("square_off", xv.square(), &[&x], move |u| {
                vec![Some(u.mul(&xv).mul_scalar(2.02))]
            });
            vec![Some(g.mul(&x2).mul_scalar(3.0))]
        },
    )
}

/// Mutation 2: `a·b` whose graph-building rule takes the other operand as
/// a constant (`Var::constant(b)` instead of `nodes.input(1, &b)`): the
/// gradients' values are right, their cross derivatives are lost.
fn mul_detached(a: &Var, b: &Var) -> Var {
    let (av, bv) = (a.value(), b.value());
    let (sa, sb) = (av.clone(), bv.clone());
    Var::from_op_with_graph(
        "mul_detached",
        av.mul(&bv),
        &[a, b],
        move |g| vec![Some(g.mul(&bv)), Some(g.mul(&av))],
        move |g, _| {
            vec![
                Some(g.mul(&Var::constant(sb.clone()))),
                Some(g.mul(&Var::constant(sa.clone()))),
            ]
        },
    )
}

#[test]
fn gradgradcheck_fails_a_mutated_second_order_rule() {
    for opts in [GradcheckOptions::default(), GradcheckOptions::fast()] {
        let e = gradgradcheck_named(
            |v| cube_with_wrong_second_order(&v[0]),
            &[("x", randn(&[2, 3], 10))],
            &opts,
        )
        .unwrap_err();
        println!("cube, second-order rule 1 % off:\n{e}");
        let r = e.report().expect("a failed check has a report");
        let failed: Vec<&str> = r.failures().map(|i| i.name.as_str()).collect();
        assert_eq!(failed, ["x"], "{r}");
        assert!(
            r.inputs[0]
                .verdict
                .to_string()
                .contains("consistent ratio 1.0100"),
            "{r}"
        );

        let e = gradgradcheck_named(
            |v| mul_detached(&v[0], &v[1]),
            &[("a", randn(&[2, 3], 11)), ("b", randn(&[2, 3], 12))],
            &opts,
        )
        .unwrap_err();
        println!("mul, saved operands detached in its graph-building rule:\n{e}");
        let r = e.report().expect("a failed check has a report");
        let failed: Vec<&str> = r.failures().map(|i| i.name.as_str()).collect();
        assert_eq!(failed, ["a", "b"], "{r}");
    }
}

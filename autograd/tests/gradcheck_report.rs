//! Gradcheck reports: every input's figures, pass or fail, in full and fast
//! mode; named inputs; the table; JSON; and what fast mode can and cannot
//! catch (the measured cases of the `gradcheck` module's docs).

use autograd::{
    gradcheck, gradcheck_named, CheckMode, GradcheckError, GradcheckOptions, Location, Tolerance,
    Var, Verdict,
};
use tensor::{DType, Rng, Tensor};

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.0, 1.0, DType::F64, &mut Rng::new(seed))
}

/// x², with a backward that multiplies the gradient of element `at` by
/// `factor` (1 is the right rule).
fn square_off_at(x: &Var, at: usize, factor: f64) -> Var {
    let saved = x.value();
    Var::from_op("square_off_at", saved.square(), &[x], move |g| {
        let mut d = g.mul(&saved).mul_scalar(2.0).to_vec_f64();
        d[at] *= factor;
        vec![Some(Tensor::from_vec(d, saved.shape()))]
    })
}

#[test]
fn a_passing_check_reports_every_input() {
    let (x, w) = (randn(&[2, 3], 1), randn(&[3], 2));
    let report = gradcheck_named(
        |v| v[0].mul(&v[1]).exp().sum(&[1], false),
        &[("x", x), ("w", w)],
        &GradcheckOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(report.passed());
    assert_eq!(report.mode, CheckMode::Full);
    assert_eq!(report.eps, 1e-6);
    assert_eq!(report.tolerance, Tolerance::STRICT);
    assert_eq!(report.output_shape, vec![2]);
    let names: Vec<&str> = report.inputs.iter().map(|i| i.name.as_str()).collect();
    assert_eq!(names, ["x", "w"]);
    for (input, (shape, n)) in report.inputs.iter().zip([(vec![2, 3], 6), (vec![3], 3)]) {
        assert_eq!((&input.shape, input.checked), (&shape, n));
        assert!(input.passed() && input.projections.is_empty());
        assert!(input.max_abs_error < 1e-8, "{report}");
        assert!(input.max_rel_error < 1e-7, "{report}");
        assert_eq!(input.verdict, Verdict::Pass);
        let Some((Location::Element { input: at, output }, c)) = &input.worst else {
            panic!("full mode gives the worst element: {report}");
        };
        assert_eq!((at.len(), output.len()), (shape.len(), 1));
        assert!(c.analytic != 0.0 && c.abs_error() <= input.max_abs_error);
    }
    let table = report.to_string();
    assert!(
        table.contains(
            "eps 1e-6, pass if |analytic − numeric| ≤ 1e-6·max(‖g‖, |numeric|) + 256·ε·F/eps"
        ),
        "{table}"
    );
    let rows: Vec<&str> = table.lines().filter(|l| l.ends_with("PASS")).collect();
    assert_eq!(rows.len(), 2, "{table}");
    assert!(
        rows[0].starts_with("x ") && rows[1].starts_with("w "),
        "{table}"
    );
}

#[test]
fn unnamed_inputs_are_numbered() {
    let report = gradcheck(
        |v| v[0].add(&v[1]).sum_all(),
        &[randn(&[2], 3), randn(&[2], 4)],
        &GradcheckOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.inputs[0].name, "input 0");
    assert_eq!(report.inputs[1].name, "input 1");
}

#[test]
fn fast_mode_names_the_input_and_gives_each_projection() {
    let opts = GradcheckOptions {
        projections: 3,
        ..GradcheckOptions::fast()
    };
    let report = gradcheck_named(
        |v| v[0].matmul(&v[1]).exp(),
        &[("a", randn(&[3, 4], 5)), ("b", randn(&[4, 2], 6))],
        &opts,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.mode, CheckMode::Fast);
    for input in &report.inputs {
        assert_eq!((input.checked, input.projections.len()), (3, 3));
        assert!(matches!(input.worst, Some((Location::Projection(p), _)) if p < 3));
        let largest = input
            .projections
            .iter()
            .map(|p| p.abs_error())
            .fold(0.0, f64::max);
        assert_eq!(input.max_abs_error, largest);
    }
    let table = report.to_string();
    assert!(table.contains("3 proj."), "{table}");
    assert!(
        table.contains("a: |analytic − numeric| per projection: "),
        "{table}"
    );

    // A wrong rule: the failing input is named, the right one passes.
    let err = gradcheck_named(
        |v| square_off_at(&v[0], 0, 1.0).add(&square_off_at(&v[1], 1, 3.0)),
        &[("right", randn(&[2, 2], 7)), ("wrong", randn(&[2, 2], 8))],
        &GradcheckOptions::fast(),
    )
    .expect_err("a rule three times too large at one element of four");
    let report = err.report().expect("a mismatch");
    let failed: Vec<&str> = report.failures().map(|i| i.name.as_str()).collect();
    assert_eq!(failed, ["wrong"]);
    assert!(err
        .to_string()
        .starts_with("gradcheck failed for wrong ('wrong': FAIL: "));
    assert!(err.to_string().contains("FAIL"), "{err}");
}

#[test]
fn a_float32_input_is_refused_by_name() {
    let err = gradcheck_named(
        |v| v[0].mul(&v[1]).sum_all(),
        &[
            ("x", randn(&[2], 1)),
            ("w", randn(&[2], 2).to_dtype(DType::F32)),
        ],
        &GradcheckOptions::default(),
    )
    .unwrap_err();
    assert_eq!(
        err,
        GradcheckError::NotFloat64 {
            name: "w".into(),
            dtype: DType::F32
        }
    );
    assert!(err.report().is_none());
    assert!(err.to_string().contains("input 'w' is f32"), "{err}");
}

#[test]
fn a_nan_gradient_fails_and_is_reported() {
    let nan_backward = |x: &Var| {
        let shape = x.shape();
        Var::from_op("nan_backward", x.value().square(), &[x], move |_| {
            vec![Some(Tensor::from_vec(vec![f64::NAN; 3], &shape))]
        })
    };
    for opts in [GradcheckOptions::default(), GradcheckOptions::fast()] {
        let err = gradcheck(|v| nan_backward(&v[0]), &[randn(&[3], 9)], &opts)
            .expect_err("a NaN gradient must fail");
        let input = &err.report().expect("a mismatch").inputs[0];
        assert!(!input.passed());
        assert!(input.max_abs_error.is_nan() && input.max_rel_error.is_nan());
        let (_, worst) = input.worst.as_ref().expect("compared");
        assert!(worst.analytic.is_nan(), "{err}");
    }
}

#[test]
fn the_report_serialises_to_json() {
    let report = gradcheck_named(
        |v| v[0].exp(),
        &[("x", randn(&[2], 10))],
        &GradcheckOptions::default(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["mode"], "full");
    assert_eq!(json["tolerance"]["rule"], "scale_free");
    assert_eq!(json["tolerance"]["rtol"], 1e-6);
    let input = &json["inputs"][0];
    assert_eq!(
        (input["name"].as_str(), input["checked"].as_u64()),
        (Some("x"), Some(2))
    );
    assert_eq!(input["verdict"]["verdict"], "pass");
    let worst = &input["worst"];
    assert!(worst[0]["element"]["input"].is_array(), "{json}");
    assert!(worst[1]["analytic"].is_f64(), "{json}");
}

fn report_of(r: Result<autograd::GradcheckReport, GradcheckError>) -> autograd::GradcheckReport {
    match r {
        Ok(r) | Err(GradcheckError::Mismatch(r)) => r,
        Err(e) => panic!("{e}"),
    }
}

/// The measured cases of the module docs: a rule wrong everywhere and a
/// rule wrong at one element, in full and fast mode.
#[test]
fn what_fast_mode_catches_and_misses() {
    let x = randn(&[32, 32], 11);
    let run = |at: usize, factor: f64, opts: &GradcheckOptions| {
        report_of(gradcheck_named(
            |v| square_off_at(&v[0], at, factor),
            &[("x", x.clone())],
            opts,
        ))
    };
    let (full, fast) = (GradcheckOptions::strict(), GradcheckOptions::fast());
    // Every element's rule wrong by 1 %: both modes fail, on the ratio.
    let wrong_everywhere = |opts: &GradcheckOptions| {
        let f = |v: &[Var]| {
            let x = v[0].value();
            Var::from_op("square_1pc", x.square(), &[&v[0]], move |g| {
                vec![Some(g.mul(&x).mul_scalar(2.02))]
            })
        };
        report_of(gradcheck(f, std::slice::from_ref(&x), opts))
    };
    for opts in [&full, &fast] {
        let r = wrong_everywhere(opts);
        println!("1 % off everywhere:\n{r}");
        assert!(
            matches!(&r.inputs[0].verdict, Verdict::Fail(e) if e.starts_with("consistent ratio 1.0100 over")),
            "{r}"
        );
    }

    // Element [7, 7] alone wrong by 1 %: full mode names it; fast mode
    // sees it only through u's share of that element (about 1/32 here),
    // and lets it through.
    let at = 7 * 32 + 7;
    let (a, b) = (run(at, 1.01, &full), run(at, 1.01, &fast));
    println!("1 % off at [7, 7], full:\n{a}\nfast:\n{b}");
    assert!(!a.passed());
    assert!(matches!(
        &a.inputs[0].worst,
        Some((Location::Element { input, .. }, _)) if input == &[7, 7]
    ));
    assert!(b.passed(), "{b}");
    // The same element wrong by a factor 2: both modes catch it.
    assert!(!run(at, 2.0, &full).passed());
    let c = run(at, 2.0, &fast);
    println!("twice too large at [7, 7], fast:\n{c}");
    assert!(!c.passed(), "{c}");
}

/// PyTorch's rule passes a gradient 1 % off once its entries are small
/// against atol (a function scaled by 1e-4 here); the scale-free rule
/// fails it whatever the scale.
#[test]
fn the_scale_free_rule_does_not_depend_on_the_scale() {
    let x = randn(&[12, 16], 12);
    let off = |v: &[Var], weight: f64| {
        let x = v[0].value();
        let y = x.square().mul_scalar(weight).sum_all();
        Var::from_op("square_1pc", y, &[&v[0]], move |g| {
            vec![Some(
                x.mul_scalar(2.02 * weight).mul(&g.broadcast_to(x.shape())),
            )]
        })
    };
    for weight in [1.0, 1e-2, 1e-4] {
        for opts in [GradcheckOptions::strict(), GradcheckOptions::fast()] {
            let r = report_of(gradcheck(
                |v| off(v, weight),
                std::slice::from_ref(&x),
                &opts,
            ));
            assert!(!r.passed(), "weight {weight}: {r}");
        }
        let torch = report_of(gradcheck(
            |v| off(v, weight),
            std::slice::from_ref(&x),
            &GradcheckOptions::pytorch(),
        ));
        println!("weight {weight}, PyTorch's rule:\n{torch}");
        assert_eq!(torch.passed(), weight < 1e-2, "{torch}");
    }
}

/// A kink within the step is excused with its evidence; a wrong rule next
/// to the same kink is not.
#[test]
fn a_kink_is_excused_only_with_evidence() {
    // |x| with an element 3e-7 from its kink: the step 1e-6 straddles it.
    let mut values = randn(&[4, 5], 13).to_vec_f64();
    values[6] = 3e-7;
    let x = Tensor::from_vec(values, &[4, 5]);
    let r = report_of(gradcheck(
        |v| v[0].abs().sum_all(),
        std::slice::from_ref(&x),
        &GradcheckOptions::strict(),
    ));
    println!("{r}");
    assert!(
        matches!(&r.inputs[0].verdict, Verdict::Kink(e) if e.starts_with("1 of 20 elements")),
        "{r}"
    );
    assert!(r.passed());
    let table = r.to_string();
    assert!(
        table.contains("kink") && table.contains("input 0: kink: "),
        "{table}"
    );

    // The same kink and a rule 1 % off at another element.
    let wrong = |v: &[Var]| square_off_at(&v[0].abs(), 2, 1.01).sum_all();
    let r = report_of(gradcheck(
        wrong,
        std::slice::from_ref(&x),
        &GradcheckOptions::strict(),
    ));
    println!("{r}");
    assert!(!r.passed(), "{r}");
}

/// Tolerances are printed as a person writes them.
#[test]
fn the_header_prints_tolerances_readably() {
    let opts = GradcheckOptions {
        eps: 1e-7,
        tolerance: Tolerance::Pytorch {
            atol: 1e-8 * 3.0,
            rtol: 1e-6,
        },
        ..GradcheckOptions::strict()
    };
    let r = report_of(gradcheck(|v| v[0].exp(), &[randn(&[2], 14)], &opts));
    assert_eq!(
        r.header(),
        "gradcheck, full Jacobian, output [2]: eps 1e-7, pass if |analytic − numeric| ≤ 3e-8 + 1e-6·|numeric| (PyTorch's rule)"
    );
}

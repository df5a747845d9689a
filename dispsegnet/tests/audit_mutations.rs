//! The mutation matrix of docs/audit.md: backward rules broken on purpose
//! (×1.01, ×1.001, a sign flip, ×1.01 at one element only) in every
//! built-in loss term, the census example's term, a `Var::from_op` term
//! with its own backward, and the ops `warp`, `conv2d`,
//! `depth_soft_argmin` and a `Var::from_op` op, each checked by the
//! default `gradcheck` (strict, full mode; and fast mode), by the audit of
//! terms (`audit_outputs`, fast as the `audit` program's default, and
//! full) and by the audit of parameters (`audit_params`, fast and full, at
//! 64×128: the network does not train at 12×16), at term weights 1, 0.01
//! and 1e-4 and at sizes 12×16 and 64×128. Every broken cell must FAIL and
//! every check of the unbroken code must pass; each test prints its part
//! of the table of docs/audit.md and then fails, with the reports, on any
//! cell that did not.
//!
//! Not cells, by construction: an error at one element in fast mode (a
//! random projection gives that element a share of about 1/√n) and in the
//! parameter audit (a parameter's gradient sums over every pixel); full
//! mode catches them. Full mode at 64×128 only for the `from_op` term
//! (two evaluations of a term per pixel are too slow for CI otherwise).

#[path = "../examples/census_loss/term.rs"]
mod census_term;

use std::collections::BTreeMap;
use std::sync::Mutex;

use autograd::{gradcheck_named, GradcheckError, GradcheckOptions, GradcheckReport, Var};
use dispsegnet::audit::{audit_outputs, audit_params};
use dispsegnet::loss::{Loss, LossCache, LossInputs, LossTerm};
use dispsegnet::model::{DispSegNet, ModelConfig, Outputs};
use layers::Module;
use tensor::{DType, Rng, Tensor};

/// A backward rule broken on purpose.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mutation {
    /// The whole gradient times this factor (−1: a sign flip).
    Factor(f64),
    /// The gradient of one element (the middle pixel's) ×1.01.
    OneElement,
}

const MUTATIONS: [(&str, Mutation); 4] = [
    ("×1.01", Mutation::Factor(1.01)),
    ("×1.001", Mutation::Factor(1.001)),
    ("sign flip", Mutation::Factor(-1.0)),
    ("one element ×1.01", Mutation::OneElement),
];

const WEIGHTS: [f64; 3] = [1.0, 1e-2, 1e-4];
const SMALL: (usize, usize) = (12, 16);
const LARGE: (usize, usize) = (64, 128);

/// The gradient flowing back through `x` multiplied by `factor`.
fn scaled_grad(x: &Var, factor: f64) -> Var {
    Var::from_op("scaled_grad", x.value(), &[x], move |g| {
        vec![Some(g.mul_scalar(factor))]
    })
}

/// The gradient flowing back through `x` ×1.01 at the middle element of
/// its first channel.
fn one_element_off(x: &Var) -> Var {
    let s = x.shape();
    let at = (s[2] / 2) * s[3] + s[3] / 2;
    Var::from_op("one_element_off", x.value(), &[x], move |g| {
        let mut d = g.to_vec_f64();
        d[at] *= 1.01;
        vec![Some(Tensor::from_vec(d, g.shape()))]
    })
}

/// `term` (one of a loss's) times `weight`, its backward broken by
/// `mutation`: a factor on the whole gradient, or one element of its
/// gradient into the output `read`.
struct Mutated {
    inner: Loss,
    name: String,
    read: &'static str,
    mutation: Option<Mutation>,
    weight: f64,
}

impl LossTerm for Mutated {
    fn name(&self) -> &str {
        &self.name
    }
    fn compute(&self, out: &Outputs, batch: &LossInputs, cache: &mut LossCache) -> Var {
        let out = match self.mutation {
            Some(Mutation::OneElement) => {
                let x = one_element_off(out.get(self.read).expect("an output"));
                out.clone().with(self.read, x).expect("an output")
            }
            _ => out.clone(),
        };
        let terms = self.inner.compute_with(&out, batch, cache);
        let v = terms.get(&self.name).expect("its own term").clone();
        let v = match self.mutation {
            Some(Mutation::Factor(c)) => scaled_grad(&v, c),
            _ => v,
        };
        v.mul_scalar(self.weight)
    }
}

/// A second-order smoothness of the refined left disparity with a
/// Charbonnier penalty, mean √(δ² + 0.01) over the horizontal second
/// differences δ, as a `Var::from_op` with its own backward, broken in
/// that backward by `mutation`.
struct Charbonnier {
    mutation: Option<Mutation>,
    weight: f64,
}

impl LossTerm for Charbonnier {
    fn name(&self) -> &str {
        "charbonnier"
    }
    fn compute(&self, out: &Outputs, _: &LossInputs, _: &mut LossCache) -> Var {
        let d = &out.left.disp;
        let w = d.shape()[3];
        let dd = d
            .narrow(3, 0, w - 2)
            .add(&d.narrow(3, 2, w - 2))
            .sub(&d.narrow(3, 1, w - 2).mul_scalar(2.0));
        let x = dd.value();
        let root = x.square().add_scalar(0.01).sqrt();
        let value = root.mean_all().mul_scalar(self.weight);
        let scale = self.weight / x.numel() as f64;
        let mutation = self.mutation;
        Var::from_op("charbonnier", value, &[&dd], move |g| {
            let mut d = x
                .div(&root)
                .mul_scalar(scale)
                .mul(&g.broadcast_to(x.shape()))
                .to_vec_f64();
            match mutation {
                Some(Mutation::Factor(c)) => d.iter_mut().for_each(|v| *v *= c),
                Some(Mutation::OneElement) => {
                    let s = x.shape();
                    d[(s[2] / 2) * s[3] + s[3] / 2] *= 1.01;
                }
                None => {}
            }
            vec![Some(Tensor::from_vec(d, x.shape()))]
        })
    }
}

/// A term subject: builds the term (broken or not, at a weight) and says
/// which output its one-element mutation breaks and which parameters of
/// the network lie upstream of what it reads: a weight and a small one
/// (two to four elements, for full mode) whose gradient is not zero by
/// construction (a bias of the last layer is not: the soft argmin ignores
/// a constant added to every cost, and second differences one added to
/// the disparity).
struct TermSubject {
    name: String,
    read: &'static str,
    params: [&'static str; 2],
}

impl TermSubject {
    fn term(&self, mutation: Option<Mutation>, weight: f64) -> Box<dyn LossTerm> {
        match self.name.as_str() {
            "charbonnier" => Box::new(Charbonnier { mutation, weight }),
            name => {
                let inner = if name == "census" {
                    Loss::default()
                        .with(census_term::Census { radius: 3 }, 1.0)
                        .unwrap()
                } else {
                    Loss::paper().only(&[name]).unwrap()
                };
                Box::new(Mutated {
                    inner,
                    name: name.to_string(),
                    read: self.read,
                    mutation,
                    weight,
                })
            }
        }
    }

    fn loss(&self, mutation: Option<Mutation>, weight: f64) -> Loss {
        Loss::default()
            .with_shared(self.term(mutation, weight).into(), 1.0)
            .unwrap()
    }
}

fn term_subjects() -> Vec<TermSubject> {
    let mut subjects: Vec<TermSubject> = Loss::paper()
        .names()
        .map(|name| {
            let view = if name.ends_with("left") {
                "left"
            } else {
                "right"
            };
            let (read, params) = match name.split('.').next().unwrap() {
                "init" => (
                    if view == "left" {
                        "disp_init.left"
                    } else {
                        "disp_init.right"
                    },
                    ["cost.e4.conv.weight", "cost.d0.bn.bias"],
                ),
                "ref" => (
                    if view == "left" {
                        "disp.left"
                    } else {
                        "disp.right"
                    },
                    ["refine.out.weight", "refine.res2.c.bn.bias"],
                ),
                _ => (
                    if view == "left" {
                        "logits.left"
                    } else {
                        "logits.right"
                    },
                    ["seg.classifier.weight", "seg.mix.bn.bias"],
                ),
            };
            TermSubject {
                name: name.to_string(),
                read,
                params,
            }
        })
        .collect();
    for name in ["census", "charbonnier"] {
        subjects.push(TermSubject {
            name: name.into(),
            read: "disp.left",
            params: ["refine.out.weight", "refine.res2.c.bn.bias"],
        });
    }
    subjects
}

/// Disparities uniform in [0.3, 2.7), at least 0.1 from a whole pixel
/// (where the warp's bilinear weights switch).
fn disparity(h: usize, w: usize, rng: &mut Rng) -> Tensor {
    let v: Vec<f64> = Tensor::rand_uniform(&[1, 1, h, w], 0.3, 2.7, DType::F64, rng)
        .to_vec_f64()
        .into_iter()
        .map(|d| d.floor() + (d - d.floor()).clamp(0.1, 0.9))
        .collect();
    Tensor::from_vec(v, &[1, 1, h, w])
}

/// Random outputs and a random pair of `size`, every pixel labelled.
fn point((h, w): (usize, usize)) -> (Outputs, LossInputs) {
    let mut rng = Rng::new(5);
    let normal = |shape: &[usize], rng: &mut Rng| {
        Var::constant(Tensor::randn(shape, 0.0, 1.0, DType::F64, rng))
    };
    let (dl, dr) = (disparity(h, w, &mut rng), disparity(h, w, &mut rng));
    let mut out = Outputs::from_disparities(&Var::constant(dl), &Var::constant(dr));
    for view in ["left", "right"] {
        let d = disparity(h, w, &mut rng);
        out = out
            .with(&format!("disp_init.{view}"), Var::constant(d))
            .unwrap()
            .with(&format!("logits.{view}"), normal(&[1, 19, h, w], &mut rng))
            .unwrap()
            .with(
                &format!("embedding.{view}"),
                normal(&[1, 4, h, w], &mut rng),
            )
            .unwrap()
            .with(
                &format!("embedding_lo.{view}"),
                // 1/8 of the size as the network's, at least the 3 the
                // smoothness terms' second differences need.
                normal(
                    &[1, 4, h.div_ceil(8).max(3), w.div_ceil(8).max(3)],
                    &mut rng,
                ),
            )
            .unwrap();
    }
    let mut image = || Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F64, &mut rng);
    let (left, right) = (image(), image());
    let labels: Vec<f64> = (0..h * w).map(|i| ((i * 7) % 19) as f64).collect();
    let batch = LossInputs {
        left,
        right,
        labels: Some(Tensor::from_vec(labels, &[1, h, w])),
    };
    (out, batch)
}

fn report(r: Result<GradcheckReport, GradcheckError>) -> GradcheckReport {
    match r {
        Ok(r) | Err(GradcheckError::Mismatch(r)) => r,
        Err(e) => panic!("{e}"),
    }
}

/// The cells of the matrix: for each (subject, check) and mutation (or
/// the correct code), how many of its weights gave the expected verdict
/// (FAIL for a mutation, pass for the correct code), and every cell that
/// did not, with its report.
#[derive(Default)]
struct Matrix {
    rows: Vec<(String, String)>,
    cells: BTreeMap<(String, String, String), (usize, usize)>,
    wrong: Vec<String>,
}

type Tally = Mutex<Matrix>;

const CORRECT: &str = "correct";

#[allow(clippy::too_many_arguments)]
fn record(
    tally: &Tally,
    subject: &str,
    mutation: Option<&str>,
    check: &str,
    weight: f64,
    failed: bool,
    report: &dyn std::fmt::Display,
) {
    let mut t = tally.lock().unwrap();
    let row = (subject.to_string(), check.to_string());
    if !t.rows.contains(&row) {
        t.rows.push(row);
    }
    let mutation = mutation.unwrap_or(CORRECT);
    let expected = mutation != CORRECT;
    let e = t
        .cells
        .entry((subject.to_string(), check.to_string(), mutation.to_string()))
        .or_default();
    e.0 += usize::from(failed == expected);
    e.1 += 1;
    if failed != expected {
        let verdict = if failed { "FAILED" } else { "PASSED" };
        t.wrong.push(format!(
            "{subject}, {mutation}, {check}, weight {weight}: {verdict}\n{report}"
        ));
    }
}

/// The checks of one term: (check name, options, size) for `gradcheck`
/// into the output its one-element mutation breaks, and for the audit of
/// terms into every output it reads.
fn term_checks(subject: &TermSubject) -> Vec<(&'static str, GradcheckOptions, (usize, usize))> {
    let mut checks = vec![
        ("full", GradcheckOptions::strict(), SMALL),
        ("fast", GradcheckOptions::fast(), SMALL),
        ("fast", GradcheckOptions::fast(), LARGE),
    ];
    // Full mode at 64×128 costs two evaluations per pixel: the from_op
    // term alone is cheap enough to run it in CI.
    if subject.name == "charbonnier" {
        checks.push(("full", GradcheckOptions::strict(), LARGE));
    }
    checks
}

fn size_text((h, w): (usize, usize)) -> String {
    format!("{h}×{w}")
}

fn run_term(
    subject: &TermSubject,
    points: &BTreeMap<(usize, usize), (Outputs, LossInputs)>,
    tally: &Tally,
) {
    let mutations =
        std::iter::once((None, None)).chain(MUTATIONS.iter().map(|(n, m)| (Some(*n), Some(*m))));
    for (mname, mutation) in mutations {
        for (mode, opts, size) in term_checks(subject) {
            // Fast mode sees one element among many only through its share
            // of a random direction (about 1/√n): by construction not a
            // cell it can claim; full mode catches it.
            if mutation == Some(Mutation::OneElement) && mode == "fast" {
                continue;
            }
            let (out, batch) = &points[&size];
            for weight in WEIGHTS {
                let term = subject.term(mutation, weight);
                let read = out.get(subject.read).unwrap().value();
                // The term's constants (the smoothness weights) held at the point.
                let mut cache = LossCache::default();
                autograd::no_grad(|| term.compute(out, batch, &mut cache));
                let g = report(gradcheck_named(
                    |v| {
                        let o = out.clone().with(subject.read, v[0].clone()).unwrap();
                        term.compute(&o, batch, &mut cache.constants_only())
                    },
                    &[(subject.read, read)],
                    &opts,
                ));
                let label = format!("gradcheck {mode} {}", size_text(size));
                record(tally, &subject.name, mname, &label, weight, !g.passed(), &g);

                let checks =
                    audit_outputs(out, batch, &subject.loss(mutation, weight), &opts).unwrap();
                let failed = checks.iter().any(|c| !c.passed());
                let label = format!("audit terms {mode} {}", size_text(size));
                record(
                    tally,
                    &subject.name,
                    mname,
                    &label,
                    weight,
                    failed,
                    &checks
                        .iter()
                        .map(ToString::to_string)
                        .collect::<Vec<_>>()
                        .join("\n"),
                );
            }
        }
    }
}

/// A network small enough for the parameter audit's cells (each a few
/// forward passes at 64×128 in float64).
fn micro_network() -> DispSegNet {
    let config = ModelConfig {
        width: 2,
        features: 2,
        embed: 2,
        psp: 4,
        refine_channels: 2,
        ..ModelConfig::tiny()
    };
    let model = DispSegNet::new(config, 3).unwrap();
    model.to_dtype(DType::F64);
    model.train();
    model
}

fn run_params(
    subject: &TermSubject,
    model: &DispSegNet,
    batch: &LossInputs,
    size: (usize, usize),
    tally: &Tally,
) {
    let mutations = std::iter::once((None, None)).chain(
        MUTATIONS
            .iter()
            .filter(|(_, m)| *m != Mutation::OneElement)
            .map(|(n, m)| (Some(*n), Some(*m))),
    );
    for (mname, mutation) in mutations {
        for (mode, opts) in [
            ("fast", GradcheckOptions::fast()),
            ("full", GradcheckOptions::strict()),
        ] {
            // Full mode perturbs every element: the smaller parameter.
            let params: &[&str] = if mode == "full" {
                &subject.params[1..]
            } else {
                &subject.params
            };
            for weight in WEIGHTS {
                let loss = Loss::default()
                    .with_shared(subject.term(mutation, 1.0).into(), weight)
                    .unwrap();
                let check = audit_params(model, batch, &loss, params, &opts).unwrap();
                let label = format!("audit params {mode} {}", size_text(size));
                record(
                    tally,
                    &subject.name,
                    mname,
                    &label,
                    weight,
                    !check.passed(),
                    &check,
                );
            }
        }
    }
}

/// √(x² + 0.01) element by element, as a `Var::from_op` with its own
/// backward x / √(x² + 0.01).
fn charbonnier_op(x: &Var) -> Var {
    let t = x.value();
    let root = t.square().add_scalar(0.01).sqrt();
    let slope = t.div(&root);
    Var::from_op("charbonnier", root, &[x], move |g| {
        vec![Some(g.mul(&slope))]
    })
}

/// Named random inputs of an op at an (h, w) size.
type OpInputs = fn((usize, usize), &mut Rng) -> Vec<(&'static str, Tensor)>;

/// An op checked as a scalar function of its inputs, Σ r ⊙ op(x) with a
/// fixed random r, times a weight.
struct OpSubject {
    name: &'static str,
    inputs: OpInputs,
    op: fn(&[Var]) -> Var,
}

fn op_subjects() -> [OpSubject; 4] {
    [
        OpSubject {
            name: "warp",
            inputs: |(h, w), rng| {
                vec![
                    (
                        "image",
                        Tensor::randn(&[1, 2, h, w], 0.0, 1.0, DType::F64, rng),
                    ),
                    ("disparity", disparity(h, w, rng)),
                ]
            },
            op: |v| v[0].warp(&v[1], -1.0),
        },
        OpSubject {
            name: "conv2d",
            inputs: |(h, w), rng| {
                vec![
                    ("x", Tensor::randn(&[1, 2, h, w], 0.0, 1.0, DType::F64, rng)),
                    (
                        "weight",
                        Tensor::randn(&[3, 2, 3, 3], 0.0, 1.0, DType::F64, rng),
                    ),
                    ("bias", Tensor::randn(&[3], 0.0, 1.0, DType::F64, rng)),
                ]
            },
            op: |v| v[0].conv2d(&v[1], Some(&v[2]), [1, 1], [1, 1], [1, 1]),
        },
        OpSubject {
            name: "depth_soft_argmin",
            inputs: |(h, w), rng| {
                vec![(
                    "cost",
                    Tensor::randn(&[1, 3, h, w], 0.0, 1.0, DType::F64, rng),
                )]
            },
            op: |v| v[0].depth_soft_argmin(6),
        },
        OpSubject {
            name: "from_op √(x² + 0.01)",
            inputs: |(h, w), rng| {
                vec![("x", Tensor::randn(&[1, 2, h, w], 0.0, 1.0, DType::F64, rng))]
            },
            op: |v| charbonnier_op(&v[0]),
        },
    ]
}

fn run_op(subject: &OpSubject, tally: &Tally) {
    let mutations =
        std::iter::once((None, None)).chain(MUTATIONS.iter().map(|(n, m)| (Some(*n), Some(*m))));
    for (mname, mutation) in mutations {
        for (mode, opts, size) in [
            ("full", GradcheckOptions::strict(), SMALL),
            ("fast", GradcheckOptions::fast(), SMALL),
            ("fast", GradcheckOptions::fast(), LARGE),
        ] {
            if mutation == Some(Mutation::OneElement) && mode == "fast" {
                continue;
            }
            let inputs = (subject.inputs)(size, &mut Rng::new(6));
            for weight in WEIGHTS {
                let f = |v: &[Var]| {
                    let mut v = v.to_vec();
                    if mutation == Some(Mutation::OneElement) {
                        v[0] = one_element_off(&v[0]);
                    }
                    let mut y = (subject.op)(&v);
                    if let Some(Mutation::Factor(c)) = mutation {
                        y = scaled_grad(&y, c);
                    }
                    let r = Tensor::randn(&y.shape(), 0.0, 1.0, DType::F64, &mut Rng::new(9));
                    y.mul(&Var::constant(r)).sum_all().mul_scalar(weight)
                };
                let g = report(gradcheck_named(f, &inputs, &opts));
                let label = format!("gradcheck {mode} {}", size_text(size));
                record(tally, subject.name, mname, &label, weight, !g.passed(), &g);
            }
        }
    }
}

/// Prints the matrix (one row per subject and check, one column per
/// mutation; a cell is `FAIL` or `pass` with the count of weights that gave
/// it, `-` where the check does not apply) and fails on any cell that did
/// not give the expected verdict, with its report.
fn finish(tally: Tally) {
    let t = tally.into_inner().unwrap();
    let columns: Vec<&str> = std::iter::once(CORRECT)
        .chain(MUTATIONS.iter().map(|(n, _)| *n))
        .collect();
    println!("| subject | check | {} |", columns.join(" | "));
    println!("|---|---|{}", "---|".repeat(columns.len()));
    for (subject, check) in &t.rows {
        let cells: Vec<String> = columns
            .iter()
            .map(|m| {
                match t
                    .cells
                    .get(&(subject.clone(), check.clone(), m.to_string()))
                {
                    None => "-".to_string(),
                    Some((right, of)) if right == of => {
                        let v = if *m == CORRECT { "pass" } else { "FAIL" };
                        format!("{v} {right}/{of}")
                    }
                    Some((right, of)) => format!("**{right}/{of} as expected**"),
                }
            })
            .collect();
        println!("| {subject} | {check} | {} |", cells.join(" | "));
    }
    assert!(
        t.wrong.is_empty(),
        "{} cells did not give the expected verdict:\n\n{}",
        t.wrong.len(),
        t.wrong.join("\n\n")
    );
}

#[test]
fn every_broken_term_fails_every_check() {
    let tally = Tally::default();
    let points: BTreeMap<_, _> = [SMALL, LARGE].into_iter().map(|s| (s, point(s))).collect();
    for subject in term_subjects() {
        run_term(&subject, &points, &tally);
    }
    finish(tally);
}

#[test]
fn every_broken_op_fails_gradcheck() {
    let tally = Tally::default();
    for subject in op_subjects() {
        run_op(&subject, &tally);
    }
    finish(tally);
}

#[test]
fn every_broken_term_fails_the_parameter_audit() {
    let tally = Tally::default();
    let model = micro_network();
    // The network trains at 64×128 and not at 12×16: batch norm in
    // training needs two values per channel at the cost network's coarsest
    // level, which 12×16 (padded to 64×64) does not give.
    let (_, batch) = point(LARGE);
    for subject in term_subjects() {
        run_params(&subject, &model, &batch, LARGE, &tally);
    }
    finish(tally);
}

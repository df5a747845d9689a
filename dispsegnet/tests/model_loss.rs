//! The losses as named, weighted terms (SPEC §4): hand-worked values, the
//! paper's weights, dropping, adding and differentiating single terms.

use autograd::Var;
use dispsegnet::loss::{
    regularisation, segmentation_name, term_name, total_loss, Loss, LossCache, LossInputs,
    LossTerm, LossTerms, LossWeights, Stage, Term,
};
use dispsegnet::model::{Outputs, ViewOutputs};
use tensor::{DType, Rng, Tensor, View};

fn rand(shape: &[usize], lo: f64, hi: f64, rng: &mut Rng) -> Tensor {
    Tensor::rand_uniform(shape, lo, hi, DType::F64, rng)
}

/// Random outputs of a 1×·×8×12 pair, each a parameter.
fn outputs(rng: &mut Rng) -> Outputs {
    let mut view = || ViewOutputs {
        disp_init: Var::param(rand(&[1, 1, 8, 12], 0.0, 3.0, rng)),
        disp: Var::param(rand(&[1, 1, 8, 12], 0.0, 3.0, rng)),
        logits: Var::param(rand(&[1, 19, 8, 12], -1.0, 1.0, rng)),
        embedding: Var::param(rand(&[1, 4, 8, 12], -1.0, 1.0, rng)),
        embedding_lo: Var::param(rand(&[1, 4, 4, 6], -1.0, 1.0, rng)),
    };
    Outputs {
        left: view(),
        right: view(),
    }
}

fn inputs(rng: &mut Rng, labels: bool) -> LossInputs {
    LossInputs {
        left: rand(&[1, 3, 8, 12], -1.0, 1.0, rng),
        right: rand(&[1, 3, 8, 12], -1.0, 1.0, rng),
        labels: labels.then(|| {
            let v: Vec<f64> = (0..96).map(|i| (i % 19) as f64).collect();
            Tensor::from_vec(v, &[1, 8, 12])
        }),
    }
}

#[test]
fn regularisation_by_hand() {
    // D = 1 at (1, 2) of a 3×5 map, 0 elsewhere; a constant image, so the
    // edge weights are exp(0) = 1. ∂²x on row 1 at x = 1, 2, 3: 1, −2, 1,
    // the other rows 0: mean |·| = 4/9. ∂²y at y = 1: −2 at x = 2, else 0:
    // mean 2/5. L_r = 4/9 + 2/5 = 38/45.
    let mut d = vec![0.0; 15];
    d[7] = 1.0;
    let disp = Var::constant(Tensor::from_vec(d, &[1, 1, 3, 5]));
    let image = Var::constant(Tensor::zeros(&[1, 3, 3, 5], DType::F64));
    let r = regularisation(&disp, &image).value().item();
    assert!((r - 38.0 / 45.0).abs() < 1e-15, "{r}");
}

#[test]
fn paper_weights_are_stage_times_term() {
    let w = LossWeights::paper();
    let close = |name: &str, want: f64| {
        let got = w
            .get(name)
            .unwrap_or_else(|| panic!("no weight for {name}"));
        assert!((got - want).abs() < 1e-15, "{name}: {got} != {want}");
    };
    for v in [View::Left, View::Right] {
        close(&term_name(Stage::Init, Term::Photometric, v), 0.3 * 0.8);
        close(&term_name(Stage::Init, Term::Consistency, v), 0.3 * 0.01);
        close(
            &term_name(Stage::Init, Term::Regularisation, v),
            0.3 * 0.001,
        );
        close(&term_name(Stage::Refined, Term::Photometric, v), 0.7 * 0.8);
        close(&term_name(Stage::Refined, Term::Consistency, v), 0.7 * 0.05);
        close(&term_name(Stage::Refined, Term::Smoothness, v), 0.7 * 0.005);
        close(&segmentation_name(v), 0.1);
        assert_eq!(w.get(&term_name(Stage::Init, Term::Smoothness, v)), None);
        assert_eq!(
            w.get(&term_name(Stage::Refined, Term::Regularisation, v)),
            None
        );
    }
    assert_eq!(w.iter().count(), 14);
    assert_eq!(
        term_name(Stage::Refined, Term::Smoothness, View::Left),
        "ref.smoothness.left"
    );
}

#[test]
fn total_is_the_weighted_sum_of_the_terms() {
    let mut rng = Rng::new(1);
    let (o, x) = (outputs(&mut rng), inputs(&mut rng, true));
    let w = LossWeights::paper();
    let (total, terms) = total_loss(&o, &x, &w).unwrap();
    let manual: f64 = terms
        .values()
        .iter()
        .map(|(n, v)| w.get(n).unwrap() * v)
        .sum();
    assert!((total.value().item() - manual).abs() < 1e-12);
    assert_eq!(terms.names().count(), 14);
    assert!(terms.values().values().all(|v| v.is_finite() && *v > 0.0));
}

#[test]
fn weights_can_change_terms_be_dropped_and_added() {
    let mut rng = Rng::new(2);
    let (o, x) = (outputs(&mut rng), inputs(&mut rng, true));
    let base = LossTerms::compute(&o, &x, &LossWeights::paper())
        .unwrap()
        .values();

    // Drop the whole initial stage, double the segmentation weight.
    let mut w = LossWeights::paper();
    for name in base.keys().filter(|n| n.starts_with("init.")) {
        w.remove(name);
    }
    w.scale("segmentation.", 2.0);
    // Add a term of one's own: the mean refined left disparity.
    let mut terms = LossTerms::compute(&o, &x, &w).unwrap();
    assert!(terms.names().all(|n| !n.starts_with("init.")));
    terms.insert("mine.mean_disp", o.left.disp.mean_all());
    w.set("mine.mean_disp", 0.5);
    let total = terms.total(&w).value().item();
    let want: f64 = base
        .iter()
        .filter(|(n, _)| !n.starts_with("init."))
        .map(|(n, v)| {
            LossWeights::paper().get(n).unwrap()
                * v
                * if n.starts_with("segmentation.") {
                    2.0
                } else {
                    1.0
                }
        })
        .sum::<f64>()
        + 0.5 * o.left.disp.value().mean_all().item();
    assert!((total - want).abs() < 1e-12, "{total} != {want}");

    // A weight of 0 computes a term for logging without counting it.
    let mut w = LossWeights::empty();
    w.set("init.smoothness.left", 0.0);
    let terms = LossTerms::compute(&o, &x, &w).unwrap();
    assert!(terms.get("init.smoothness.left").unwrap().value().item() > 0.0);
    assert_eq!(terms.total(&w).value().item(), 0.0);
}

#[test]
#[should_panic(expected = "terms without a weight [\"mine\"]")]
fn a_term_without_a_weight_is_refused() {
    let mut rng = Rng::new(3);
    let (o, x) = (outputs(&mut rng), inputs(&mut rng, true));
    let w = LossWeights::paper();
    let mut terms = LossTerms::compute(&o, &x, &w).unwrap();
    terms.insert("mine", o.left.disp.mean_all());
    terms.total(&w);
}

#[test]
fn the_gradient_of_one_term() {
    // The left photometric term of the refined stage depends on D_L (and
    // the images) only: its gradient reaches disp.left, not disp.right
    // nor the initial disparities.
    let mut rng = Rng::new(4);
    let (o, x) = (outputs(&mut rng), inputs(&mut rng, true));
    let terms = LossTerms::compute(&o, &x, &LossWeights::paper()).unwrap();
    let g = terms.grad(
        "ref.photometric.left",
        &[&o.left.disp, &o.right.disp, &o.left.disp_init],
    );
    assert!(g[0]
        .as_ref()
        .is_some_and(|g| g.abs().sum_all().item() > 0.0));
    assert!(g[1].is_none());
    assert!(g[2].is_none());
}

#[test]
fn without_labels_segmentation_is_zero() {
    let mut rng = Rng::new(5);
    let (o, x) = (outputs(&mut rng), inputs(&mut rng, false));
    let terms = LossTerms::compute(&o, &x, &LossWeights::paper()).unwrap();
    assert_eq!(terms.get("segmentation.left").unwrap().value().item(), 0.0);
    assert_eq!(terms.get("segmentation.right").unwrap().value().item(), 0.0);
    // and the logits get no gradient from the total
    let total = terms.total(&LossWeights::paper());
    let g = autograd::grad(&total, &total.value().ones_like(), &[&o.left.logits]);
    assert!(g[0].is_none());
}

/// Σ of the refined left disparity's squares: a term of one's own.
struct SquaredDisp;

impl LossTerm for SquaredDisp {
    fn name(&self) -> &str {
        "squared_disp"
    }
    fn compute(&self, out: &Outputs, _: &LossInputs, _: &mut LossCache) -> Var {
        out.left.disp.square().sum_all()
    }
}

#[test]
fn a_term_of_ones_own_is_weighted_and_differentiated_like_the_built_ins() {
    let mut rng = Rng::new(6);
    let (o, x) = (outputs(&mut rng), inputs(&mut rng, true));
    let paper = Loss::paper();
    let mine = Loss::paper().with(SquaredDisp, 0.25).unwrap();
    assert_eq!(mine.names().last(), Some("squared_disp"));
    // The built-in terms through the loss are those of LossTerms::compute.
    let (base, terms) = paper.total(&o, &x);
    assert_eq!(
        terms.values(),
        LossTerms::compute(&o, &x, &LossWeights::paper())
            .unwrap()
            .values()
    );
    let (total, terms) = mine.total(&o, &x);
    let d = o.left.disp.value();
    let squares = d.square().sum_all().item();
    assert_eq!(terms.get("squared_disp").unwrap().value().item(), squares);
    let want = base.value().item() + 0.25 * squares;
    assert!((total.value().item() - want).abs() < 1e-12);
    // Its gradient adds 0.25 · 2·D to the paper loss's.
    let g = |t: &Var| {
        autograd::grad(t, &t.value().ones_like(), &[&o.left.disp])[0]
            .clone()
            .unwrap()
    };
    let (with, without) = (g(&total), g(&base));
    let extra = with
        .sub(&without)
        .sub(&d.mul_scalar(0.5))
        .to_vec_f64()
        .into_iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(extra < 1e-12, "{extra}");
    // One term alone, by name; an unknown name is refused, naming it.
    assert_eq!(mine.only(&["squared_disp"]).unwrap().names().count(), 1);
    let e = mine.only(&["nope"]).err().unwrap().to_string();
    assert!(
        e.starts_with("loss term 'nope': not a term of this loss"),
        "{e}"
    );
    let mut w = LossWeights::paper();
    w.set("ref.photometric.middle", 1.0);
    let e = Loss::builtin(&w).err().unwrap().to_string();
    assert!(
        e.contains("'ref.photometric.middle': not a built-in term"),
        "{e}"
    );
    // So do the terms computed by name (they left the name out, and their
    // total then panicked).
    let e = LossTerms::compute(&o, &x, &w).err().unwrap().to_string();
    assert!(
        e.contains("'ref.photometric.middle': not a built-in term"),
        "{e}"
    );
}

//! The losses of SPEC §4, as named terms with weights.
//!
//! Every term is one view's part of one loss of one stage, named
//! `<stage>.<loss>.<view>`: stage `init` (on D_init) or `ref` (on the
//! refined D), loss `photometric`, `consistency`, `regularisation` or
//! `smoothness`, view `left` or `right`; plus `segmentation.left`
//! (CE of the left logits) and `segmentation.right` (CE of the right logits
//! warped into the left view). [`LossWeights`] maps names to weights (the
//! paper's by default: stage weight × loss weight), [`LossTerms::compute`]
//! computes the built-in terms a set of weights names, and
//! [`LossTerms::total`] sums them. Research code may change or drop a
//! weight, insert a term of its own (with a weight), or differentiate a
//! single term.

mod diff;
#[cfg(test)]
mod semantic_weight_tests;
mod ssim;
mod table;
mod terms;

use std::collections::BTreeMap;

use autograd::{grad, no_grad, Var};
use tensor::{Tensor, View};

pub use diff::{diff1, diff2, interior, Axis};
pub use ssim::ssim_dist;
pub use table::{LossSet, TableTerm};
pub use terms::{
    consistency, photometric, regularisation, segmentation, smoothness, smoothness_weight,
    SMOOTHNESS_CAP,
};

use crate::model::{Outputs, ViewOutputs};

/// The two disparity stages the losses apply to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The soft-argmin disparity D_init.
    Init,
    /// The refined disparity D.
    Refined,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Init => "init",
            Stage::Refined => "ref",
        }
    }
}

/// The unsupervised losses computed at each stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Term {
    Photometric,
    Consistency,
    Regularisation,
    Smoothness,
}

impl Term {
    pub const ALL: [Term; 4] = [
        Term::Photometric,
        Term::Consistency,
        Term::Regularisation,
        Term::Smoothness,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Term::Photometric => "photometric",
            Term::Consistency => "consistency",
            Term::Regularisation => "regularisation",
            Term::Smoothness => "smoothness",
        }
    }
}

fn view_name(v: View) -> &'static str {
    match v {
        View::Left => "left",
        View::Right => "right",
    }
}

/// The name of a stage term, e.g. `ref.smoothness.left`.
pub fn term_name(stage: Stage, term: Term, view: View) -> String {
    format!("{}.{}.{}", stage.name(), term.name(), view_name(view))
}

/// The name of a segmentation part: `segmentation.left` (left logits) or
/// `segmentation.right` (right logits warped into the left view).
pub fn segmentation_name(view: View) -> String {
    format!("segmentation.{}", view_name(view))
}

/// Weights by term name. A term is computed and counted exactly when it
/// has a weight here (a weight of 0 computes it for logging only).
#[derive(Clone, Debug, PartialEq)]
pub struct LossWeights(BTreeMap<String, f64>);

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights::paper()
    }
}

impl LossWeights {
    /// No term at all.
    pub fn empty() -> LossWeights {
        LossWeights(BTreeMap::new())
    }

    /// SPEC §4: 0.3·L_init + 0.7·L_ref + 0.1·L_seg with
    /// L_init = 0.8·L_p + 0.01·L_c + 0.001·L_r and
    /// L_ref = 0.8·L_p + 0.05·L_c + 0.005·L_s, every term over both views.
    pub fn paper() -> LossWeights {
        let mut w = LossWeights::empty();
        let stages = [
            (
                Stage::Init,
                0.3,
                [
                    (Term::Photometric, 0.8),
                    (Term::Consistency, 0.01),
                    (Term::Regularisation, 0.001),
                ],
            ),
            (
                Stage::Refined,
                0.7,
                [
                    (Term::Photometric, 0.8),
                    (Term::Consistency, 0.05),
                    (Term::Smoothness, 0.005),
                ],
            ),
        ];
        for (stage, sw, terms) in stages {
            for (term, tw) in terms {
                for view in [View::Left, View::Right] {
                    w.set(&term_name(stage, term, view), sw * tw);
                }
            }
        }
        for view in [View::Left, View::Right] {
            w.set(&segmentation_name(view), 0.1);
        }
        w
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.get(name).copied()
    }

    /// Set (or add) the weight of a term.
    pub fn set(&mut self, name: &str, weight: f64) {
        self.0.insert(name.to_string(), weight);
    }

    /// Drop a term: it is neither computed nor counted.
    pub fn remove(&mut self, name: &str) -> Option<f64> {
        self.0.remove(name)
    }

    /// Multiply the weight of every term whose name starts with `prefix`
    /// (e.g. `"init."` for a whole stage).
    pub fn scale(&mut self, prefix: &str, factor: f64) {
        for (_, w) in self.0.iter_mut().filter(|(n, _)| n.starts_with(prefix)) {
            *w *= factor;
        }
    }

    pub fn contains(&self, name: &str) -> bool {
        self.0.contains_key(name)
    }

    pub fn iter(&self) -> impl Iterator<Item = (&str, f64)> {
        self.0.iter().map(|(n, w)| (n.as_str(), *w))
    }
}

/// What the losses compare the outputs with: the two views (`N×3×H×W`, in
/// [−1, 1]) and, where the data set has them, the left view's labels
/// (`N×H×W` train ids, 255 unlabelled).
#[derive(Clone)]
pub struct LossInputs {
    pub left: Tensor,
    pub right: Tensor,
    pub labels: Option<Tensor>,
}

/// The reconstructions of one stage (SPEC §3), computed once and shared by
/// the photometric and consistency terms.
struct Reconstructions {
    /// I_L' = warp(I_R, D_L, −1), I_R' = warp(I_L, D_R, +1).
    once: [Var; 2],
    /// I_L'' = warp(I_R', D_L, −1), I_R'' = warp(I_L', D_R, +1).
    twice: Option<[Var; 2]>,
}

fn stage_disp(v: &ViewOutputs, stage: Stage) -> &Var {
    match stage {
        Stage::Init => &v.disp_init,
        Stage::Refined => &v.disp,
    }
}

/// The values the losses treat as constants (the smoothness terms'
/// left-right weights), by term name. `LossTerms::compute_with` computes
/// the missing ones from the outputs and uses those present, so that a
/// numeric audit can hold them at the point it checks.
#[derive(Clone, Default)]
pub struct Detached(BTreeMap<String, Tensor>);

impl Detached {
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.0.get(name)
    }
}

/// Loss terms by name.
#[derive(Clone, Default)]
pub struct LossTerms(BTreeMap<String, Var>);

impl LossTerms {
    /// The built-in terms named in `weights`, on the network's outputs.
    /// Without labels both segmentation parts are 0.
    pub fn compute(outputs: &Outputs, inputs: &LossInputs, weights: &LossWeights) -> LossTerms {
        LossTerms::compute_with(outputs, inputs, weights, &mut Detached::default())
    }

    /// As `compute`, taking the constants of the losses from `detached`
    /// where it has them and storing those it computes there.
    pub fn compute_with(
        outputs: &Outputs,
        inputs: &LossInputs,
        weights: &LossWeights,
        detached: &mut Detached,
    ) -> LossTerms {
        let images = [
            Var::constant(inputs.left.clone()),
            Var::constant(inputs.right.clone()),
        ];
        let views = [&outputs.left, &outputs.right];
        let mut terms = LossTerms::default();
        for stage in [Stage::Init, Stage::Refined] {
            let wanted = |t: Term| {
                [View::Left, View::Right]
                    .iter()
                    .any(|&v| weights.contains(&term_name(stage, t, v)))
            };
            let d = [stage_disp(views[0], stage), stage_disp(views[1], stage)];
            let mut rec: Option<Reconstructions> = None;
            if wanted(Term::Photometric) || wanted(Term::Consistency) {
                let once = [images[1].warp(d[0], -1.0), images[0].warp(d[1], 1.0)];
                let twice = wanted(Term::Consistency)
                    .then(|| [once[1].warp(d[0], -1.0), once[0].warp(d[1], 1.0)]);
                rec = Some(Reconstructions { once, twice });
            }
            for (i, view) in [View::Left, View::Right].into_iter().enumerate() {
                let other = 1 - i;
                // The sign of the warp that brings the other view into this one.
                let sign = if i == 0 { -1.0 } else { 1.0 };
                for term in Term::ALL {
                    let name = term_name(stage, term, view);
                    if !weights.contains(&name) {
                        continue;
                    }
                    let value = match term {
                        Term::Photometric => {
                            let r = rec.as_ref().expect("reconstructions computed");
                            photometric(&images[i], &r.once[i])
                        }
                        Term::Consistency => {
                            let r = rec.as_ref().expect("reconstructions computed");
                            let twice = r.twice.as_ref().expect("second warps computed");
                            consistency(&images[i], &twice[i])
                        }
                        Term::Regularisation => regularisation(d[i], &images[i]),
                        Term::Smoothness => {
                            let w = detached.0.entry(name.clone()).or_insert_with(|| {
                                no_grad(|| smoothness_weight(d[i], &d[other].warp(d[i], sign)))
                            });
                            smoothness(d[i], w, &views[i].embedding_lo)
                        }
                    };
                    terms.insert(&name, value);
                }
            }
        }
        let seg = [
            segmentation_name(View::Left),
            segmentation_name(View::Right),
        ];
        if seg.iter().any(|n| weights.contains(n)) {
            let parts = match &inputs.labels {
                Some(labels) => {
                    let (l, r) = segmentation(
                        &outputs.left.logits,
                        &outputs.right.logits,
                        &outputs.left.disp,
                        labels,
                    );
                    [l, r]
                }
                None => {
                    let like = outputs.left.logits.value();
                    let zero = Var::constant(Tensor::zeros_on(&[], like.dtype(), like.device()));
                    [zero.clone(), zero]
                }
            };
            for (name, value) in seg.iter().zip(parts) {
                if weights.contains(name) {
                    terms.insert(name, value);
                }
            }
        }
        terms
    }

    pub fn get(&self, name: &str) -> Option<&Var> {
        self.0.get(name)
    }

    /// Add (or replace) a term; give it a weight before calling `total`.
    pub fn insert(&mut self, name: &str, value: Var) {
        self.0.insert(name.to_string(), value);
    }

    pub fn remove(&mut self, name: &str) -> Option<Var> {
        self.0.remove(name)
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.keys().map(|s| s.as_str())
    }

    pub fn iter(&self) -> impl Iterator<Item = (&str, &Var)> {
        self.0.iter().map(|(n, v)| (n.as_str(), v))
    }

    /// Each term's value, for logging.
    pub fn values(&self) -> BTreeMap<String, f64> {
        self.0
            .iter()
            .map(|(n, v)| (n.clone(), v.value().item()))
            .collect()
    }

    /// Σ weight·term. Every term must have a weight and every weight a
    /// term (a misspelt name would otherwise be dropped without a word);
    /// a mismatch panics naming the names.
    pub fn total(&self, weights: &LossWeights) -> Var {
        let unweighted: Vec<&str> = self.names().filter(|n| !weights.contains(n)).collect();
        let missing: Vec<&str> = weights
            .iter()
            .map(|(n, _)| n)
            .filter(|n| !self.0.contains_key(*n))
            .collect();
        assert!(
            unweighted.is_empty() && missing.is_empty(),
            "LossTerms::total: terms without a weight {unweighted:?}, weights without a term {missing:?}"
        );
        self.0
            .iter()
            .map(|(n, v)| v.mul_scalar(weights.get(n).expect("checked above")))
            .reduce(|a, b| a.add(&b))
            .expect("LossTerms::total: no terms")
    }

    /// The gradient of one term with respect to `wrt` (parameters or
    /// outputs). Like any backward pass it uses up the graph it runs
    /// through: run the forward pass again before differentiating anything
    /// else of it.
    pub fn grad(&self, name: &str, wrt: &[&Var]) -> Vec<Option<Tensor>> {
        let term = self
            .get(name)
            .unwrap_or_else(|| panic!("LossTerms::grad: no term '{name}'"));
        grad(term, &term.value().ones_like(), wrt)
    }
}

/// The paper's total loss and its terms (SPEC §4).
pub fn total_loss(
    outputs: &Outputs,
    inputs: &LossInputs,
    weights: &LossWeights,
) -> (Var, LossTerms) {
    let terms = LossTerms::compute(outputs, inputs, weights);
    (terms.total(weights), terms)
}

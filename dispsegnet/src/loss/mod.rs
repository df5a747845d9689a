//! The losses of SPEC §4, as named terms with weights, and the API for
//! terms of your own.
//!
//! A [`Loss`] is a list of [`LossTerm`]s with weights: `Σ weight · term`.
//! The built-in terms are each one view's part of one loss of one stage,
//! named `<stage>.<loss>.<view>`: stage `init` (on D_init) or `ref` (on
//! the refined D), loss `photometric`, `consistency`, `regularisation` or
//! `smoothness`, view `left` or `right`; plus `segmentation.left` (CE of
//! the left logits) and `segmentation.right` (CE of the right logits
//! warped into the left view). [`Loss::paper`] is the paper's loss;
//! [`LossWeights`] maps names to weights, and [`Loss::builtin`] makes the
//! built-in terms a set of weights names.
//!
//! A term of your own implements [`LossTerm`] (a name and a scalar
//! function of the [`Outputs`] and the batch, [`LossInputs`]) and joins a
//! loss with [`Loss::with`]; `dispsegnet::train::train_with` trains the
//! run's built-in terms plus such extra terms, and logs, plots,
//! checkpoints and audits them alike. [`LossTerms`] holds one
//! evaluation's values by name: its total, its values for the log, or the
//! gradient of one term.
//!
//! ```
//! use dispsegnet::loss::{Loss, LossInputs};
//! use dispsegnet::model::{DispSegNet, Preset};
//! use autograd::Var;
//! use tensor::{DType, Rng, Tensor};
//!
//! let model = DispSegNet::preset(Preset::Tiny, 0);
//! let mut rng = Rng::new(0);
//! let mut image = || Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F32, &mut rng);
//! let batch = LossInputs { left: image(), right: image(), labels: None };
//! let out = model.forward(&Var::constant(batch.left.clone()), &Var::constant(batch.right.clone()));
//! let (total, terms) = Loss::paper().total(&out, &batch);
//! assert_eq!(terms.names().count(), 14);
//! assert!(total.value().item() > 0.0);
//! ```

mod builtin;
mod diff;
mod occlusion;
#[cfg(test)]
mod semantic_weight_tests;
mod ssim;
mod table;
mod term;
mod terms;

use std::collections::BTreeMap;

use autograd::{grad, Var};
use tensor::{Tensor, View};

pub use diff::{diff1, diff2, interior, Axis};
pub use occlusion::{
    masked_photometric, occlusion_mask, OccludedPhotometric, OCCLUSION_LR_THRESHOLD,
};
pub use ssim::ssim_dist;
pub use table::{LossSet, TableTerm};
pub use term::{Loss, LossCache, LossTerm};
pub use terms::{
    consistency, photometric, regularisation, segmentation, smoothness, smoothness_weight,
    SMOOTHNESS_CAP,
};

use crate::model::Outputs;

/// The two disparity stages the losses apply to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The soft-argmin disparity D_init.
    Init,
    /// The refined disparity D.
    Refined,
}

impl Stage {
    /// The stage's part of a term name: `init` or `ref`.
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
    /// L_p: SSIM and L1 of the image against its reconstruction from the
    /// other view ([`photometric`]).
    Photometric,
    /// L_c: L1 of the image against its reconstruction warped there and
    /// back ([`consistency`]).
    Consistency,
    /// L_r: edge-aware second differences of D_init ([`regularisation`]).
    Regularisation,
    /// L_s: second differences of the refined D weighted by semantic and
    /// left-right edges ([`smoothness`]).
    Smoothness,
}

impl Term {
    /// The four, in the order of SPEC §4.
    pub const ALL: [Term; 4] = [
        Term::Photometric,
        Term::Consistency,
        Term::Regularisation,
        Term::Smoothness,
    ];

    /// The loss's part of a term name, e.g. `photometric`.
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

/// The kind of a term, by its name: the middle part of
/// `<stage>.<kind>.<view>` (the built-ins' form: `photometric` of
/// `ref.photometric.left`, `segmentation` of `segmentation.left`), or the
/// whole name if it has no dot. The curves and the progress bar sum the
/// terms of each kind.
pub fn term_kind(name: &str) -> &str {
    name.split('.').rev().nth(1).unwrap_or(name)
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

    /// The weight of a term, if it has one.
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

    /// Whether a term has a weight.
    pub fn contains(&self, name: &str) -> bool {
        self.0.contains_key(name)
    }

    /// Each name with its weight, in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, f64)> {
        self.0.iter().map(|(n, w)| (n.as_str(), *w))
    }
}

/// What the losses compare the outputs with: the two views (`N×3×H×W`, in
/// [−1, 1]) and, where the data set has them, the left view's labels
/// (`N×H×W` train ids, 255 unlabelled).
#[derive(Clone)]
pub struct LossInputs {
    /// The left view, `N×3×H×W`.
    pub left: Tensor,
    /// The right view, `N×3×H×W`.
    pub right: Tensor,
    /// The left view's train ids, `N×H×W`, if the data set has labels.
    pub labels: Option<Tensor>,
}

/// Loss terms by name.
#[derive(Clone, Default)]
pub struct LossTerms(BTreeMap<String, Var>);

impl LossTerms {
    /// The built-in terms named in `weights`, on the network's outputs; a
    /// name that is no built-in term is an error, as [`Loss::builtin`]
    /// says. Without labels both segmentation parts are 0.
    pub fn compute(
        outputs: &Outputs,
        inputs: &LossInputs,
        weights: &LossWeights,
    ) -> Result<LossTerms, crate::Error> {
        Ok(Loss::builtin(weights)?.compute(outputs, inputs))
    }

    /// The term of this name.
    pub fn get(&self, name: &str) -> Option<&Var> {
        self.0.get(name)
    }

    /// Add (or replace) a term; give it a weight before calling `total`.
    pub fn insert(&mut self, name: &str, value: Var) {
        self.0.insert(name.to_string(), value);
    }

    /// Drop a term (give `total` weights without it).
    pub fn remove(&mut self, name: &str) -> Option<Var> {
        self.0.remove(name)
    }

    /// The terms' names, in name order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.0.keys().map(|s| s.as_str())
    }

    /// Each term by name, in name order.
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

/// The total loss of the built-in terms `weights` names, and the terms
/// (SPEC §4 with [`LossWeights::paper`]); a name that is no built-in term
/// is an error.
pub fn total_loss(
    outputs: &Outputs,
    inputs: &LossInputs,
    weights: &LossWeights,
) -> Result<(Var, LossTerms), crate::Error> {
    let terms = LossTerms::compute(outputs, inputs, weights)?;
    Ok((terms.total(weights), terms))
}

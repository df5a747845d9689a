//! A loss as named, weighted terms, each a function of the network's
//! outputs and the batch ([`LossTerm`]). The built-in terms of SPEC §4 are
//! terms like any other: training, logging, checkpoints and the audit see
//! no difference between theirs and one of your own.

use std::collections::BTreeMap;
use std::sync::Arc;

use autograd::{no_grad, Var};
use tensor::{DType, Tensor};

use super::builtin::Builtin;
use super::{LossInputs, LossTerms, LossWeights};
use crate::model::Outputs;
use crate::Error;

/// One term of a loss: a name and a scalar function of the network's
/// outputs and the batch, written with `autograd` ops so that backward
/// differentiates it like the built-in terms.
///
/// ```
/// use autograd::Var;
/// use dispsegnet::loss::{Loss, LossCache, LossInputs, LossTerm};
/// use dispsegnet::model::Outputs;
///
/// /// The two views' mean disparities should agree.
/// struct MeanAgreement;
///
/// impl LossTerm for MeanAgreement {
///     fn name(&self) -> &str {
///         "mean_agreement"
///     }
///     fn compute(&self, out: &Outputs, _batch: &LossInputs, _cache: &mut LossCache) -> Var {
///         out.left.disp.mean_all().sub(&out.right.disp.mean_all()).square()
///     }
/// }
///
/// // The paper's loss plus this term at weight 0.01: what
/// // `dispsegnet::train::train_with` trains on when given it as `extra`.
/// let loss = Loss::paper().with(MeanAgreement, 0.01)?;
/// assert_eq!(loss.weights().get("mean_agreement"), Some(0.01));
/// assert_eq!(loss.names().count(), 15);
/// // A name is a term's identity in the log, the curves and checkpoints.
/// assert!(loss.with(MeanAgreement, 1.0).is_err());
/// # Ok::<(), dispsegnet::Error>(())
/// ```
pub trait LossTerm: Send + Sync {
    /// The term's name in `log.jsonl`, on the progress bar, in
    /// `curves.png` and in checkpoints; unique within a loss. The curves
    /// and the progress bar sum terms by kind ([`super::term_kind`]: the
    /// middle part of `<stage>.<kind>.<view>`, the built-ins' form, or the
    /// whole name if it has no dot): name a term `census` or
    /// `ref.census.left`, not `my.census`.
    fn name(&self) -> &str;

    /// The term's value: a scalar `Var` (one element). Anything it treats
    /// as a constant (no gradient flows through it, as the smoothness
    /// terms' left-right weights) should come from
    /// [`LossCache::constant`], so that a gradient audit holds it at the
    /// point it checks; [`LossCache::shared`] computes a value several
    /// terms use once per evaluation.
    fn compute(&self, outputs: &Outputs, batch: &LossInputs, cache: &mut LossCache) -> Var;
}

/// What the terms of one evaluation of a loss share: values several terms
/// use (computed once, e.g. a warped image), and values treated as
/// constants. Keys are common to all terms of the loss; the built-in
/// terms' keys start with `init.`, `ref.` or `segmentation.`.
#[derive(Clone, Default)]
pub struct LossCache {
    shared: BTreeMap<String, Var>,
    constants: BTreeMap<String, Tensor>,
}

impl LossCache {
    /// The value stored under `key`, or `make(self)` stored there (it may
    /// itself use the cache).
    pub fn shared(&mut self, key: &str, make: impl FnOnce(&mut LossCache) -> Var) -> Var {
        if let Some(v) = self.shared.get(key) {
            return v.clone();
        }
        let v = make(self);
        self.shared.insert(key.to_string(), v.clone());
        v
    }

    /// The constant stored under `key`, or `make()` (run without
    /// recording gradients) stored there. An audit evaluates the loss
    /// again at nearby points with the constants of the point it checks.
    pub fn constant(&mut self, key: &str, make: impl FnOnce() -> Tensor) -> Tensor {
        if let Some(t) = self.constants.get(key) {
            return t.clone();
        }
        let t = no_grad(make);
        self.constants.insert(key.to_string(), t.clone());
        t
    }

    /// A cache holding this one's constants and nothing shared: for
    /// evaluating the loss again, on other outputs, as the same function.
    pub fn constants_only(&self) -> LossCache {
        LossCache {
            shared: BTreeMap::new(),
            constants: self.constants.clone(),
        }
    }
}

/// A loss: terms with weights, `Σ weight · term`. A weight of 0 computes
/// a term (and logs it) without counting it.
#[derive(Clone, Default)]
pub struct Loss {
    terms: Vec<(Arc<dyn LossTerm>, f64)>,
}

fn term_error(name: &str, problem: impl Into<String>) -> Error {
    Error::LossTerm {
        name: name.to_string(),
        problem: problem.into(),
    }
}

impl Loss {
    /// The paper's loss (SPEC §4): the built-in terms at
    /// [`LossWeights::paper`].
    pub fn paper() -> Loss {
        Loss::builtin(&LossWeights::paper()).expect("the paper's names are built-in terms")
    }

    /// The built-in terms `weights` names, at those weights; a name that
    /// is no built-in term is an error.
    pub fn builtin(weights: &LossWeights) -> Result<Loss, Error> {
        let mut loss = Loss::default();
        for (name, w) in weights.iter() {
            let term = Builtin::named(name).ok_or_else(|| {
                term_error(
                    name,
                    format!(
                        "not a built-in term (they are {})",
                        Builtin::names().join(", ")
                    ),
                )
            })?;
            loss = loss.with(term, w)?;
        }
        Ok(loss)
    }

    /// This loss and `term` at `weight` (a number ≥ 0). A name already in
    /// the loss, an empty name or a bad weight is an error.
    pub fn with(self, term: impl LossTerm + 'static, weight: f64) -> Result<Loss, Error> {
        self.with_shared(Arc::new(term), weight)
    }

    /// As [`Loss::with`], for a term held elsewhere too.
    pub fn with_shared(mut self, term: Arc<dyn LossTerm>, weight: f64) -> Result<Loss, Error> {
        let name = term.name();
        if name.is_empty() {
            return Err(term_error(name, "a term needs a name"));
        }
        if self.names().any(|n| n == name) {
            return Err(term_error(name, "the loss already has a term of this name"));
        }
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(term_error(
                name,
                format!("weight {weight}: a loss weight must be a number >= 0"),
            ));
        }
        self.terms.push((term, weight));
        Ok(self)
    }

    /// This loss with every term of `other` added.
    pub fn extended(self, other: &Loss) -> Result<Loss, Error> {
        other
            .terms
            .iter()
            .try_fold(self, |loss, (t, w)| loss.with_shared(Arc::clone(t), *w))
    }

    /// The terms named in `names` (a name not in the loss is an error),
    /// at their weights.
    pub fn only(&self, names: &[&str]) -> Result<Loss, Error> {
        let mut loss = Loss::default();
        for &name in names {
            let (t, w) = self
                .terms
                .iter()
                .find(|(t, _)| t.name() == name)
                .ok_or_else(|| {
                    term_error(
                        name,
                        format!(
                            "not a term of this loss (its terms: {})",
                            self.names().collect::<Vec<_>>().join(", ")
                        ),
                    )
                })?;
            loss = loss.with_shared(Arc::clone(t), *w)?;
        }
        Ok(loss)
    }

    /// No term at all.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// The terms' names, in the order they were added.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.terms.iter().map(|(t, _)| t.name())
    }

    /// Each term with its weight, in the order they were added.
    pub fn terms(&self) -> impl Iterator<Item = (&dyn LossTerm, f64)> {
        self.terms.iter().map(|(t, w)| (t.as_ref(), *w))
    }

    /// The weights by name.
    pub fn weights(&self) -> LossWeights {
        let mut w = LossWeights::empty();
        for (t, weight) in &self.terms {
            w.set(t.name(), *weight);
        }
        w
    }

    /// Each term computed once on stand-in outputs of an `h×w` pair
    /// ([`Outputs::from_disparities`] at one pixel of disparity, grey
    /// images, no labels), so that a term whose value is not a scalar is
    /// an error before a run writes anything. A term that panics on the
    /// stand-ins is left to the run.
    pub fn check_scalars(&self, (h, w): (usize, usize)) -> Result<(), Error> {
        let disp = Var::constant(Tensor::ones(&[1, 1, h, w], DType::F32));
        let outputs = Outputs::from_disparities(&disp, &disp);
        let image = Tensor::zeros(&[1, 3, h, w], DType::F32);
        let batch = LossInputs {
            left: image.clone(),
            right: image,
            labels: None,
        };
        for (t, _) in &self.terms {
            let hook = std::panic::take_hook();
            std::panic::set_hook(Box::new(|_| {}));
            let shape = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                no_grad(|| {
                    t.compute(&outputs, &batch, &mut LossCache::default())
                        .shape()
                })
            }));
            std::panic::set_hook(hook);
            if let Ok(shape) = shape {
                if shape.iter().product::<usize>() != 1 {
                    return Err(term_error(
                        t.name(),
                        format!("its value must be a scalar (one element), not of shape {shape:?}"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Every term's value on `outputs` and `batch`.
    pub fn compute(&self, outputs: &Outputs, batch: &LossInputs) -> LossTerms {
        self.compute_with(outputs, batch, &mut LossCache::default())
    }

    /// As [`Loss::compute`], sharing `cache` (its constants are used where
    /// present and stored where computed). A term whose value is not a
    /// scalar panics, naming it.
    pub fn compute_with(
        &self,
        outputs: &Outputs,
        batch: &LossInputs,
        cache: &mut LossCache,
    ) -> LossTerms {
        let mut terms = LossTerms::default();
        for (t, _) in &self.terms {
            let v = t.compute(outputs, batch, cache);
            assert_eq!(
                v.value().numel(),
                1,
                "loss term '{}' is not a scalar: shape {:?}",
                t.name(),
                v.shape()
            );
            terms.insert(t.name(), v);
        }
        terms
    }

    /// `Σ weight · term` and the terms.
    pub fn total(&self, outputs: &Outputs, batch: &LossInputs) -> (Var, LossTerms) {
        let terms = self.compute(outputs, batch);
        (terms.total(&self.weights()), terms)
    }
}

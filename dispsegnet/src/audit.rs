//! Gradient audits of the model and its loss: float64 gradchecks (central
//! differences against the analytic gradient) of
//! - each loss term into the network outputs it reads ([`audit_terms`]),
//!   the other outputs held at the values the model gives;
//! - the total loss into each parameter ([`audit_params`]), one report row
//!   per parameter (in fast mode, its own random projections).
//!
//! Each check returns a [`Check`], pass or fail: the function checked and
//! `autograd`'s report (for every input: what was checked, the largest
//! absolute and relative errors, the worst entry, the rule, and the
//! verdict with the evidence that decided it: `pass`, a kink, or a
//! failure such as a consistent ratio). Use
//! [`GradcheckOptions::strict`](autograd::GradcheckOptions::strict) (full
//! mode) or [`GradcheckOptions::fast`](autograd::GradcheckOptions::fast),
//! the `audit` program's rule: scale-free, so a term's weight, its mean
//! over pixels and the size of the pair do not decide the verdict.
//! [`audit_function`] and [`audit_second_order`] check any function of
//! named inputs, to first or second order (`audit op NAME --order 2`).
//! [`term_gradients`] and [`param_gradients`] give the analytic gradients
//! of the same checks in the model's own precision, to measure how far
//! float32 lies from float64. The `audit` program runs all of these.
//!
//! The losses treat some values as constants (the smoothness terms'
//! left-right weights, anything a term takes from
//! [`LossCache::constant`]); the audit holds them at their values at the
//! point it checks, so the numeric derivative is that of the function whose
//! gradient the code computes.
//!
//! The model and the batch must be in float64 for the gradchecks
//! (`Module::to_dtype(DType::F64)`). Batch norm runs in whatever mode the
//! model is in; in training mode every evaluation updates the running
//! statistics, so they are put back (with the parameters) when a check
//! ends. An audit fails to run with [`Error::AuditEmpty`],
//! [`Error::AuditUnknownName`] or [`Error::AuditNotFloat64`]; a gradient
//! that disagrees is a [`Check`] that did not pass.

use std::fmt;

use autograd::{
    grad, gradcheck_named, gradgradcheck_named, no_grad, GradcheckError, GradcheckOptions,
    GradcheckReport, GradgradcheckError, Var,
};
use layers::Module;
use serde::Serialize;
use tensor::{DType, Tensor};

use crate::loss::{Loss, LossCache, LossInputs, LossTerm};
use crate::model::{DispSegNet, Outputs};
use crate::Error;

pub use crate::model::OUTPUT_NAMES;

fn output(o: &Outputs, name: &str) -> Var {
    o.get(name).expect("a name of OUTPUT_NAMES").clone()
}

/// One gradcheck: what was differentiated (`term ref.photometric.left`,
/// `total loss`) and what the check found, one report row per input (an
/// output or a parameter, by name) with its verdict: `pass`, a kink with
/// its evidence, or a failure with its evidence (see `autograd`'s
/// [`Verdict`](autograd::Verdict)).
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// What was differentiated.
    pub function: String,
    /// What the check found, input by input.
    pub report: GradcheckReport,
}

impl Check {
    /// Every input's gradient passed (a kink with its evidence passes).
    pub fn passed(&self) -> bool {
        self.report.passed()
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:\n{}", self.function, self.report)
    }
}

fn check_f64(what: &str, t: &Tensor) -> Result<(), Error> {
    if t.dtype() == DType::F64 {
        Ok(())
    } else {
        Err(Error::AuditNotFloat64(what.to_string(), t.dtype()))
    }
}

fn check_batch(batch: &LossInputs) -> Result<(), Error> {
    check_f64("the left image", &batch.left)?;
    check_f64("the right image", &batch.right)
}

/// The gradcheck of any function of named float64 inputs as an audit
/// does it: a mismatch is a result, not an error.
pub fn audit_function(
    function: String,
    f: impl Fn(&[Var]) -> Var,
    inputs: &[(&str, Tensor)],
    opts: &GradcheckOptions,
) -> Result<Check, Error> {
    let report = match gradcheck_named(f, inputs, opts) {
        Ok(r) | Err(GradcheckError::Mismatch(r)) => r,
        Err(GradcheckError::NotFloat64 { name, dtype }) => {
            return Err(Error::AuditNotFloat64(name, dtype))
        }
    };
    Ok(Check { function, report })
}

/// As [`audit_function`], of the second derivative: `autograd`'s
/// [`gradgradcheck_named`] (the gradient of `⟨v, f⟩` for a random `v`,
/// checked against central differences of itself, after the two
/// first-order rules are compared). A mismatch is a result; an op without
/// a graph-building rule, or rules that disagree, an
/// [`Error::AuditSecondOrder`].
pub fn audit_second_order(
    function: String,
    f: impl Fn(&[Var]) -> Var,
    inputs: &[(&str, Tensor)],
    opts: &GradcheckOptions,
) -> Result<Check, Error> {
    let report = match gradgradcheck_named(f, inputs, opts) {
        Ok(r) | Err(GradgradcheckError::Check(GradcheckError::Mismatch(r))) => r,
        Err(GradgradcheckError::Check(GradcheckError::NotFloat64 { name, dtype })) => {
            return Err(Error::AuditNotFloat64(name, dtype))
        }
        Err(e) => return Err(Error::AuditSecondOrder(e)),
    };
    Ok(Check { function, report })
}

/// Puts a model's running statistics back when dropped.
struct KeepBuffers<'a> {
    model: &'a DispSegNet,
    saved: Vec<Tensor>,
}

impl<'a> KeepBuffers<'a> {
    fn new(model: &'a DispSegNet) -> Self {
        let saved = model.named_buffers().iter().map(|(_, b)| b.get()).collect();
        KeepBuffers { model, saved }
    }
}

impl Drop for KeepBuffers<'_> {
    fn drop(&mut self) {
        for ((_, b), t) in self.model.named_buffers().iter().zip(&self.saved) {
            b.set(t.clone());
        }
    }
}

fn forward(model: &DispSegNet, batch: &LossInputs) -> Outputs {
    model.forward(
        &Var::constant(batch.left.clone()),
        &Var::constant(batch.right.clone()),
    )
}

/// The outputs (without a graph) and the loss's constants at them.
fn point(model: &DispSegNet, batch: &LossInputs, loss: &Loss) -> (Outputs, LossCache) {
    let _keep = KeepBuffers::new(model);
    no_grad(|| {
        let outputs = forward(model, batch);
        let mut cache = LossCache::default();
        loss.compute_with(&outputs, batch, &mut cache);
        (outputs, cache)
    })
}

/// `o` with the outputs `names` replaced by `values`.
fn replaced(o: &Outputs, names: &[&str], values: &[Var]) -> Outputs {
    names.iter().zip(values).fold(o.clone(), |o, (n, v)| {
        o.with(n, v.clone()).expect("a name of OUTPUT_NAMES")
    })
}

/// The outputs a term depends on: those its gradient reaches, and those
/// whose change (a random one of 1e-3 per element) changes its value — a
/// backward rule that drops a gradient cannot hide an input that way.
fn outputs_read(
    term: &dyn LossTerm,
    o: &Outputs,
    batch: &LossInputs,
    cache: &LossCache,
) -> Vec<&'static str> {
    let params: Vec<Var> = OUTPUT_NAMES
        .iter()
        .map(|n| Var::param(output(o, n).value()))
        .collect();
    let value = term.compute(
        &replaced(o, &OUTPUT_NAMES, &params),
        batch,
        &mut cache.constants_only(),
    );
    let refs: Vec<&Var> = params.iter().collect();
    let reached = if value.requires_grad() {
        grad(&value, &value.value().ones_like(), &refs)
    } else {
        vec![None; refs.len()]
    };
    let base = value.value().item();
    let mut rng = tensor::Rng::new(0);
    OUTPUT_NAMES
        .iter()
        .zip(reached)
        .filter(|(n, g)| {
            g.is_some() || {
                let t = output(o, n).value();
                let moved = t.add(&Tensor::rand_uniform(
                    t.shape(),
                    -1e-3,
                    1e-3,
                    t.dtype(),
                    &mut rng,
                ));
                let v = no_grad(|| {
                    term.compute(
                        &replaced(o, &[**n], &[Var::constant(moved)]),
                        batch,
                        &mut cache.constants_only(),
                    )
                    .value()
                    .item()
                });
                v != base
            }
        })
        .map(|(n, _)| *n)
        .collect()
}

/// Each term of `loss` into the outputs it reads: one [`Check`] per term,
/// its inputs the outputs by name (see [`OUTPUT_NAMES`]); a term that reads
/// none (segmentation without labels) has a report without inputs.
pub fn audit_terms(
    model: &DispSegNet,
    batch: &LossInputs,
    loss: &Loss,
    opts: &GradcheckOptions,
) -> Result<Vec<Check>, Error> {
    if loss.is_empty() {
        return Err(Error::AuditEmpty);
    }
    check_batch(batch)?;
    let (fixed, cache) = point(model, batch, loss);
    terms_at(&fixed, &cache, batch, loss, opts)
}

/// As [`audit_terms`] at given outputs instead of a network's: a term of
/// your own checked on its own, on [`Outputs::from_disparities`] (and
/// whatever else it reads, set with [`Outputs::with`]), in float64.
///
/// A term whose backward is 1 % off (a second-order smoothness of the
/// disparity with a Charbonnier penalty, as a `Var::from_op` with its own
/// backward), under a weight of 0.01 at 64×128, fails fast mode and the
/// default gradcheck, each naming the input and the evidence (issue 32's
/// researcher saw both pass under fixed absolute tolerances):
///
/// ```
/// use autograd::{gradcheck_named, GradcheckOptions, Var, Verdict};
/// use dispsegnet::audit::audit_outputs;
/// use dispsegnet::loss::{Loss, LossCache, LossInputs, LossTerm};
/// use dispsegnet::model::Outputs;
/// use tensor::{DType, Rng, Tensor};
///
/// /// mean √(δ² + 0.01) over the horizontal second differences δ of the
/// /// left disparity, times `weight`; its backward is `factor` times the
/// /// gradient (1 is the right rule).
/// struct Charbonnier { weight: f64, factor: f64 }
///
/// impl LossTerm for Charbonnier {
///     fn name(&self) -> &str { "charbonnier" }
///     fn compute(&self, out: &Outputs, _: &LossInputs, _: &mut LossCache) -> Var {
///         let d = &out.left.disp;
///         let w = d.shape()[3];
///         let dd = d.narrow(3, 0, w - 2).add(&d.narrow(3, 2, w - 2)).sub(&d.narrow(3, 1, w - 2).mul_scalar(2.0));
///         let x = dd.value();
///         let root = x.square().add_scalar(0.01).sqrt();
///         let n = x.numel() as f64;
///         let value = root.mean_all().mul_scalar(self.weight);
///         let scale = self.weight * self.factor / n;
///         let pen = Var::from_op("charbonnier", value, &[&dd], move |g| {
///             vec![Some(x.div(&root).mul_scalar(scale).mul(&g.broadcast_to(x.shape())))]
///         });
///         pen
///     }
/// }
///
/// let mut rng = Rng::new(0);
/// let mut rand = |c: usize, lo, hi| Tensor::rand_uniform(&[1, c, 64, 128], lo, hi, DType::F64, &mut rng);
/// let batch = LossInputs { left: rand(3, -1.0, 1.0), right: rand(3, -1.0, 1.0), labels: None };
/// let disp = |t: Tensor| Var::constant(t);
/// let outputs = Outputs::from_disparities(&disp(rand(1, 0.3, 2.7)), &disp(rand(1, 0.3, 2.7)));
///
/// let right = Loss::default().with(Charbonnier { weight: 0.01, factor: 1.0 }, 1.0)?;
/// let checks = audit_outputs(&outputs, &batch, &right, &GradcheckOptions::fast())?;
/// assert!(checks[0].passed(), "{}", checks[0]);
///
/// let broken = Loss::default().with(Charbonnier { weight: 0.01, factor: 1.01 }, 1.0)?;
/// let checks = audit_outputs(&outputs, &batch, &broken, &GradcheckOptions::fast())?;
/// let input = &checks[0].report.inputs[0];
/// assert_eq!(input.name, "disp.left");
/// assert_eq!(input.verdict, Verdict::Fail("consistent ratio 1.0100 over 3 projections".into()));
/// assert!(checks[0].to_string().contains("disp.left: FAIL: consistent ratio 1.0100"));
///
/// // The default gradcheck (full Jacobian, the same strict rule) of the term
/// // into the disparity, as its author would run it first.
/// let term = Charbonnier { weight: 0.01, factor: 1.01 };
/// let err = gradcheck_named(
///     |v| {
///         let out = outputs.clone().with("disp.left", v[0].clone()).unwrap();
///         term.compute(&out, &batch, &mut LossCache::default())
///     },
///     &[("disp.left", outputs.left.disp.value())],
///     &GradcheckOptions::default(),
/// )
/// .unwrap_err();
/// assert!(err.to_string().contains("'disp.left': FAIL: consistent ratio 1.0100"), "{err}");
/// # Ok::<(), dispsegnet::Error>(())
/// ```
pub fn audit_outputs(
    outputs: &Outputs,
    batch: &LossInputs,
    loss: &Loss,
    opts: &GradcheckOptions,
) -> Result<Vec<Check>, Error> {
    if loss.is_empty() {
        return Err(Error::AuditEmpty);
    }
    check_batch(batch)?;
    let fixed = replaced(
        outputs,
        &OUTPUT_NAMES,
        &OUTPUT_NAMES
            .iter()
            .map(|n| Var::constant(output(outputs, n).value()))
            .collect::<Vec<_>>(),
    );
    let mut cache = LossCache::default();
    no_grad(|| loss.compute_with(&fixed, batch, &mut cache));
    terms_at(&fixed, &cache, batch, loss, opts)
}

/// Each term into the outputs it reads at `fixed`, the loss's constants
/// those of `cache`.
fn terms_at(
    fixed: &Outputs,
    cache: &LossCache,
    batch: &LossInputs,
    loss: &Loss,
    opts: &GradcheckOptions,
) -> Result<Vec<Check>, Error> {
    let mut checks = Vec::new();
    for (term, _) in loss.terms() {
        let reads = outputs_read(term, fixed, batch, cache);
        let mut inputs = Vec::new();
        for &n in &reads {
            let t = output(fixed, n).value();
            check_f64(n, &t)?;
            inputs.push((n, t));
        }
        let f = |v: &[Var]| {
            term.compute(
                &replaced(fixed, &reads, v),
                batch,
                &mut cache.constants_only(),
            )
        };
        checks.push(audit_function(
            format!("term {}", term.name()),
            f,
            &inputs,
            opts,
        )?);
    }
    Ok(checks)
}

/// The parameters named in `names` (dotted, as `Module::named_params`
/// gives them).
fn params_named(model: &DispSegNet, names: &[&str]) -> Result<Vec<(String, Var)>, Error> {
    if names.is_empty() {
        return Err(Error::AuditEmpty);
    }
    let all = model.named_params();
    names
        .iter()
        .map(|&name| {
            all.iter()
                .find(|(n, _)| n == name)
                .cloned()
                .ok_or_else(|| Error::AuditUnknownName(name.to_string()))
        })
        .collect()
}

/// The total loss into each parameter named in `names`, each its own
/// input of the gradcheck (so a failure names the parameter): in fast
/// mode each projection costs one forward and backward pass and two
/// forward passes per parameter.
pub fn audit_params(
    model: &DispSegNet,
    batch: &LossInputs,
    loss: &Loss,
    names: &[&str],
    opts: &GradcheckOptions,
) -> Result<Check, Error> {
    let params = params_named(model, names)?;
    check_batch(batch)?;
    for (n, p) in &params {
        check_f64(n, &p.value())?;
    }
    let saved: Vec<Tensor> = params.iter().map(|(_, p)| p.value()).collect();
    let _keep = KeepBuffers::new(model);
    let (_, cache) = point(model, batch, loss);
    let weights = loss.weights();
    let total_at = |x: &[Var]| -> Var {
        for ((_, p), v) in params.iter().zip(x) {
            p.set_value(v.value());
        }
        let outputs = forward(model, batch);
        let total = loss
            .compute_with(&outputs, batch, &mut cache.constants_only())
            .total(&weights);
        let wrt: Vec<Var> = params.iter().map(|(_, p)| p.clone()).collect();
        let value = total.value();
        let parents: Vec<&Var> = x.iter().collect();
        // The inputs stand for the model's own parameters: this op's
        // backward is the backward of the whole network.
        Var::from_op("audit_params", value, &parents, move |g| {
            let refs: Vec<&Var> = wrt.iter().collect();
            grad(&total, g, &refs)
                .into_iter()
                .zip(&wrt)
                .map(|(g, p)| Some(g.unwrap_or_else(|| p.value().zeros_like())))
                .collect()
        })
    };
    let inputs: Vec<(&str, Tensor)> = params
        .iter()
        .zip(&saved)
        .map(|((n, _), t)| (n.as_str(), t.clone()))
        .collect();
    let result = audit_function("total loss".into(), total_at, &inputs, opts);
    for ((_, p), t) in params.iter().zip(saved) {
        p.set_value(t);
    }
    result
}

/// The analytic gradient of each term of `loss` into the outputs named
/// with it in `reads` (as [`audit_terms`]'s reports list them), in the
/// model's and the batch's own precision.
pub fn term_gradients(
    model: &DispSegNet,
    batch: &LossInputs,
    loss: &Loss,
    reads: &[(String, Vec<String>)],
) -> Result<Vec<Vec<Tensor>>, Error> {
    let (fixed, cache) = point(model, batch, loss);
    reads
        .iter()
        .map(|(term, outputs)| {
            let one = loss.only(&[term.as_str()])?;
            let (t, _) = one.terms().next().expect("one term");
            let names: Vec<&str> = outputs.iter().map(String::as_str).collect();
            let vars: Vec<Var> = names
                .iter()
                .map(|n| Var::param(output(&fixed, n).value()))
                .collect();
            let v = t.compute(
                &replaced(&fixed, &names, &vars),
                batch,
                &mut cache.constants_only(),
            );
            let refs: Vec<&Var> = vars.iter().collect();
            Ok(grad(&v, &v.value().ones_like(), &refs)
                .into_iter()
                .zip(&vars)
                .map(|(g, x)| g.unwrap_or_else(|| x.value().zeros_like()))
                .collect())
        })
        .collect()
}

/// The analytic gradient of the total loss into each parameter named, in
/// the model's own precision (running statistics put back).
pub fn param_gradients(
    model: &DispSegNet,
    batch: &LossInputs,
    loss: &Loss,
    names: &[&str],
) -> Result<Vec<Tensor>, Error> {
    let params = params_named(model, names)?;
    let (_, cache) = point(model, batch, loss);
    let _keep = KeepBuffers::new(model);
    let total = loss
        .compute_with(&forward(model, batch), batch, &mut cache.constants_only())
        .total(&loss.weights());
    let refs: Vec<&Var> = params.iter().map(|(_, p)| p).collect();
    Ok(grad(&total, &total.value().ones_like(), &refs)
        .into_iter()
        .zip(&params)
        .map(|(g, (_, p))| g.unwrap_or_else(|| p.value().zeros_like()))
        .collect())
}

//! `gradgradcheck`: the second derivative audited as `gradcheck` audits
//! the first, as `torch.autograd.gradgradcheck` does it. For a random
//! output cotangent `v` (float64, normal, from the options' seed) the
//! function checked is
//!
//! `h(x…, v) = ∂⟨v, f(x…)⟩/∂x…` (every input's gradient, flattened and
//! concatenated),
//!
//! computed by a graph-building [`grad_vars`]; [`gradcheck`] then
//! compares `h`'s analytic vector-Jacobian products (the gradient of the
//! gradient, with respect to the inputs and to `v`) against central
//! differences of `h` itself, in full or fast mode, with the same rule and
//! the same report.
//!
//! The ops of this crate compute a first-order gradient twice: with their
//! tensor rule (what `backward` runs) and with their graph-building rule
//! (what `h` runs). Central differences of `h` test the second against its
//! own derivative only; so before that, the two first-order gradients are
//! compared at the point ([`GradgradcheckError::PathsDisagree`] if they
//! differ by more than rounding), and a first-order [`gradcheck`] of the
//! tensor rule completes the audit.
//!
//! [`gradcheck`]: super::gradcheck

use tensor::{DType, Rng, Tensor};

use super::{check_order, GradcheckError, GradcheckOptions, GradcheckReport};
use crate::{enable_grad, grad, grad_vars, no_grad, GradError, Var};

/// How far the two first-order gradients may differ, relative to the
/// larger's largest entry: rounding of a different order of operations.
const PATHS_RTOL: f64 = 1e-8;

/// Why a gradgradcheck did not pass.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GradgradcheckError {
    /// The check of the second derivative failed (or an input is not
    /// float64); its report, if any, says where.
    #[error("{0}")]
    Check(GradcheckError),
    /// The gradient could not be built as a graph (an op without a
    /// graph-building rule: the error names it).
    #[error("gradgradcheck: {0}")]
    Grad(GradError),
    /// The graph-building gradient differs from the first-order one: some
    /// op's two rules disagree.
    #[error("gradgradcheck: the graph-building gradient of '{input}' differs from the first-order one by {max_abs_diff:e} (largest entry {scale:e}): an op's graph-building rule disagrees with its tensor rule")]
    PathsDisagree {
        /// The input whose gradients differ.
        input: String,
        /// Their largest difference.
        max_abs_diff: f64,
        /// The largest entry of either.
        scale: f64,
    },
}

impl GradgradcheckError {
    /// The report of a failed check (None for the other errors).
    pub fn report(&self) -> Option<&GradcheckReport> {
        match self {
            GradgradcheckError::Check(e) => e.report(),
            _ => None,
        }
    }
}

/// Check the second derivative of `f` at `inputs` (float64): see the
/// module's documentation. The report's inputs are `input 0`, `input 1`,
/// … and `grad_output` ([`gradgradcheck_named`] names them).
pub fn gradgradcheck(
    f: impl Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport, GradgradcheckError> {
    let names: Vec<String> = (0..inputs.len()).map(|i| format!("input {i}")).collect();
    second_order(&f, &names, inputs, opts)
}

/// As [`gradgradcheck`], with a name for each input.
pub fn gradgradcheck_named(
    f: impl Fn(&[Var]) -> Var,
    inputs: &[(&str, Tensor)],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport, GradgradcheckError> {
    let names: Vec<String> = inputs.iter().map(|(n, _)| n.to_string()).collect();
    let values: Vec<Tensor> = inputs.iter().map(|(_, t)| t.clone()).collect();
    second_order(&f, &names, &values, opts)
}

fn second_order(
    f: &dyn Fn(&[Var]) -> Var,
    names: &[String],
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport, GradgradcheckError> {
    for (name, t) in names.iter().zip(inputs) {
        if t.dtype() != DType::F64 {
            return Err(GradgradcheckError::Check(GradcheckError::NotFloat64 {
                name: name.clone(),
                dtype: t.dtype(),
            }));
        }
    }
    let out_shape = no_grad(|| {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::constant(t.clone())).collect();
        f(&vars).shape()
    });
    let v = Tensor::randn(&out_shape, 0.0, 1.0, DType::F64, &mut Rng::new(opts.seed));
    same_first_order(f, names, inputs, &v)?;
    let k = inputs.len();
    let h = |vars: &[Var]| gradient_of(f, &vars[..k], &vars[k]);
    let mut all_names = names.to_vec();
    all_names.push("grad_output".into());
    let mut all_inputs = inputs.to_vec();
    all_inputs.push(v);
    check_order(2, &h, &all_names, &all_inputs, opts).map_err(GradgradcheckError::Check)
}

/// The first-order gradients of `⟨v, f⟩` by the tensor rules and by the
/// graph-building ones agree at `inputs`.
fn same_first_order(
    f: &dyn Fn(&[Var]) -> Var,
    names: &[String],
    inputs: &[Tensor],
    v: &Tensor,
) -> Result<(), GradgradcheckError> {
    let first = {
        let xs: Vec<Var> = inputs.iter().map(|t| Var::param(t.clone())).collect();
        let y = f(&xs);
        if !y.requires_grad() {
            return Ok(());
        }
        grad(&y, v, &xs.iter().collect::<Vec<_>>())
    };
    let xs: Vec<Var> = inputs.iter().map(|t| Var::param(t.clone())).collect();
    let y = f(&xs);
    let built = grad_vars(
        &y,
        &Var::constant(v.clone()),
        &xs.iter().collect::<Vec<_>>(),
        true,
    )
    .map_err(GradgradcheckError::Grad)?;
    for ((name, a), b) in names.iter().zip(first).zip(built) {
        let a = a.map(|t| t.to_vec_f64()).unwrap_or_default();
        let b = b.map(|t| t.value().to_vec_f64()).unwrap_or_default();
        let (a, b) = pad_to_same(a, b);
        let scale = a.iter().chain(&b).fold(0.0f64, |m, x| m.max(x.abs()));
        let diff = a
            .iter()
            .zip(&b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        if diff.is_nan() || diff > PATHS_RTOL * scale {
            return Err(GradgradcheckError::PathsDisagree {
                input: name.clone(),
                max_abs_diff: diff,
                scale,
            });
        }
    }
    Ok(())
}

/// Gradients given as absent are zeros.
fn pad_to_same(mut a: Vec<f64>, mut b: Vec<f64>) -> (Vec<f64>, Vec<f64>) {
    let n = a.len().max(b.len());
    a.resize(n, 0.0);
    b.resize(n, 0.0);
    (a, b)
}

/// `h(x…, v)`: every input's gradient of `⟨v, f(x…)⟩`, built as a graph,
/// flattened and concatenated (zeros where an input gets none). Inputs
/// that need no gradient (the central differences evaluate `h` under
/// `no_grad`) are replaced by fresh leaves, so that `f` is still
/// differentiated with respect to them.
fn gradient_of(f: &dyn Fn(&[Var]) -> Var, xs: &[Var], v: &Var) -> Var {
    enable_grad(|| {
        let xs: Vec<Var> = xs
            .iter()
            .map(|x| {
                if x.requires_grad() {
                    x.clone()
                } else {
                    Var::param(x.value())
                }
            })
            .collect();
        let y = f(&xs);
        let refs: Vec<&Var> = xs.iter().collect();
        let grads = if y.requires_grad() {
            grad_vars(&y, v, &refs, true).unwrap_or_else(|e| panic!("gradgradcheck: {e}"))
        } else {
            vec![None; xs.len()]
        };
        let flat: Vec<Var> = grads
            .into_iter()
            .zip(&xs)
            .map(|(g, x)| {
                let n = x.value().numel();
                g.unwrap_or_else(|| Var::constant(x.value().zeros_like()))
                    .reshape(&[n])
            })
            .collect();
        Var::cat(&flat.iter().collect::<Vec<_>>(), 0)
    })
}

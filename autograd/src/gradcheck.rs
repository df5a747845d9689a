//! Numeric audit of gradients: float64 central differences against the
//! analytic vector-Jacobian products, with PyTorch's defaults. Every call
//! returns a [`GradcheckReport`], pass or fail: for each input, what was
//! checked, the largest absolute and relative errors, the worst entry
//! (where, analytic, numeric) and the tolerances used. Printed, it is a
//! table:
//!
//! ```text
//! gradcheck, full Jacobian, output [32, 32]: eps 1e-6, pass if |analytic − numeric| ≤ 1e-5 + 1e-3·|numeric|
//! input  shape     checked  max abs err  max rel err  worst at             analytic      numeric       result
//! x      [32, 32]  1024     3.72e-3      1.00e-2      [7, 7] → out [7, 7]  -3.757497e-1  -3.720295e-1  FAIL
//! ```
//!
//! # Tolerances
//!
//! An analytic value `a` passes against the numeric `n` when
//! `|a − n| ≤ atol + rtol·|n|`, by default `atol` 1e-5 and `rtol` 1e-3
//! (PyTorch's), with `eps` 1e-6. Central differences in float64 are
//! exact to about `eps²·|f‴|` (truncation) plus `1e-16·|f| / eps`
//! (rounding): about 1e-10 for values of order 1. By that estimate the
//! defaults leave room for functions whose values reach ~1e4, and
//! tighter tolerances suit small well-scaled functions: dispsegnet's
//! model audit test uses `atol` 1e-9, `rtol` 1e-6, its projections being
//! ~5e-4, where `atol` 1e-5 alone would pass a gradient 2 % off.
//! A kink (`abs`, `max`, a ReLU) within `eps` of an input fails whatever
//! the rule: keep inputs away from them.
//!
//! # Full and fast mode
//!
//! Full mode ([`GradcheckOptions::default`]) compares every entry of the
//! Jacobian: one backward pass per output element and two forward passes
//! per input element. It finds a rule wrong at a single element, and
//! names that element.
//!
//! Fast mode ([`GradcheckOptions::fast`]) compares, for each input and
//! each of `projections` (2) random pairs, the scalar vᵀJu (v uniform in
//! [−1, 1] over the output, u a random unit vector over the input): one
//! backward and two forward passes per projection, whatever the size. It
//! catches a rule that is wrong over many elements, and names the input
//! but not the element. It misses an error confined to few elements of a
//! large input, because a wrong entry enters vᵀJu weighted by its share
//! of u (about 1/√n of the n elements) while the allowance `rtol·|vᵀJu|`
//! does not shrink. Measured (`tests/gradcheck_report.rs`) on x² over a
//! 32×32 input with the output 32×32, default tolerances:
//!
//! | the backward rule | full mode | fast mode (2 projections) |
//! |---|---|---|
//! | 1 % too large everywhere | FAIL: max abs 6.14e-2, rel 1.00e-2 | FAIL: projection errors 3.97e-3, 1.36e-3 (rel 1.00e-2) |
//! | 1 % too large at element [7, 7] only | FAIL at [7, 7]: analytic −0.37575, numeric −0.37203 | PASS: projection errors 3.71e-5, 7.46e-6 (rel 9.33e-5) |
//! | twice too large at [7, 7] only | FAIL | FAIL: projection errors 3.71e-3 (fails), 7.47e-4 (would pass alone) |
//!
//! So use fast mode where full mode is too slow (a whole model's
//! parameters), with more projections and tighter tolerances where a
//! local error matters, and full mode on small inputs for each new rule.
//!
//! Neither mode can see an error that does not reach the output: the
//! check is of the function given. A wrong `exp` rule under
//! `x.exp().softmax(1).sum_all()` passes, since the sum of a softmax is
//! constant and both gradients are zero; check the op on an output that
//! depends on it (the softmax itself, or a weighted sum).

mod report;

pub use report::{CheckMode, Comparison, GradcheckReport, InputReport, Location};

use tensor::{DType, Rng, Tensor};

use crate::{grad, no_grad, Var};
use report::max_error;

/// How to check: the perturbation, the tolerances, full or fast mode.
///
/// An analytic value `a` passes against the numeric `n` when
/// `|a − n| ≤ atol + rtol·|n|` (PyTorch's `gradcheck` rule and defaults:
/// eps 1e-6, atol 1e-5, rtol 1e-3).
#[derive(Clone, Debug)]
pub struct GradcheckOptions {
    /// Perturbation of central differences: (f(x + eps) − f(x − eps)) / 2eps.
    pub eps: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Relative tolerance (of the numeric value).
    pub rtol: f64,
    /// Check random projections vᵀJu instead of the full Jacobian (for
    /// inputs too large to perturb one element at a time).
    pub fast: bool,
    /// Random projections per input in fast mode.
    pub projections: usize,
    /// Seed of the random projections.
    pub seed: u64,
}

impl Default for GradcheckOptions {
    /// Full mode with PyTorch's tolerances.
    fn default() -> Self {
        GradcheckOptions {
            eps: 1e-6,
            atol: 1e-5,
            rtol: 1e-3,
            fast: false,
            projections: 2,
            seed: 0,
        }
    }
}

impl GradcheckOptions {
    /// Fast mode (two random projections per input) with PyTorch's
    /// tolerances.
    pub fn fast() -> Self {
        GradcheckOptions {
            fast: true,
            ..Default::default()
        }
    }
}

/// Why a gradcheck did not pass.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GradcheckError {
    /// An input is not float64: central differences in float32 are too
    /// coarse to judge a gradient by.
    #[error("gradcheck: input '{name}' is {dtype}; gradcheck needs float64 inputs (convert with Tensor::to_dtype(DType::F64))")]
    NotFloat64 {
        /// The input's name.
        name: String,
        /// Its element type.
        dtype: DType,
    },
    /// Some analytic gradient disagrees with central differences; the
    /// report has every input's figures.
    #[error("{}", mismatch_message(.0))]
    Mismatch(GradcheckReport),
}

impl GradcheckError {
    /// The report of a mismatch (None for an input that is not float64).
    pub fn report(&self) -> Option<&GradcheckReport> {
        match self {
            GradcheckError::Mismatch(r) => Some(r),
            GradcheckError::NotFloat64 { .. } => None,
        }
    }
}

/// `gradcheck failed for x, w: worst 'x' at … ` and the table.
fn mismatch_message(r: &GradcheckReport) -> String {
    let failed: Vec<&InputReport> = r.failures().collect();
    let names: Vec<&str> = failed.iter().map(|i| i.name.as_str()).collect();
    let mut s = format!("gradcheck failed for {}", names.join(", "));
    if let Some(Some((at, c))) = failed.first().map(|i| &i.worst) {
        s += &format!(
            " ('{}' at {at}: analytic {:.10e}, numeric {:.10e})",
            failed[0].name, c.analytic, c.numeric
        );
    }
    format!("{s}\n{r}")
}

/// Check the gradients of `f` at `inputs` (which must be float64) against
/// central differences. Every input is checked (its name in the report is
/// `input 0`, `input 1`, …; [`gradcheck_named`] names them); constants can
/// be captured by the closure. The report comes back on success and, in
/// [`GradcheckError::Mismatch`], on failure.
pub fn gradcheck(
    f: impl Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport, GradcheckError> {
    let names: Vec<String> = (0..inputs.len()).map(|i| format!("input {i}")).collect();
    check(&f, &names, inputs, opts)
}

/// As [`gradcheck`], with a name for each input (`f` receives the values
/// in the same order).
pub fn gradcheck_named(
    f: impl Fn(&[Var]) -> Var,
    inputs: &[(&str, Tensor)],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport, GradcheckError> {
    let names: Vec<String> = inputs.iter().map(|(n, _)| n.to_string()).collect();
    let values: Vec<Tensor> = inputs.iter().map(|(_, t)| t.clone()).collect();
    check(&f, &names, &values, opts)
}

fn check(
    f: &dyn Fn(&[Var]) -> Var,
    names: &[String],
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<GradcheckReport, GradcheckError> {
    for (name, t) in names.iter().zip(inputs) {
        if t.dtype() != DType::F64 {
            return Err(GradcheckError::NotFloat64 {
                name: name.clone(),
                dtype: t.dtype(),
            });
        }
    }
    let output_shape = no_grad(|| {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::constant(t.clone())).collect();
        f(&vars).value().shape().to_vec()
    });
    let (mode, reports) = if opts.fast {
        (CheckMode::Fast, fast_check(f, names, inputs, opts))
    } else {
        (
            CheckMode::Full,
            full_check(f, names, inputs, &output_shape, opts),
        )
    };
    let report = GradcheckReport {
        mode,
        eps: opts.eps,
        atol: opts.atol,
        rtol: opts.rtol,
        output_shape,
        inputs: reports,
    };
    if report.passed() {
        Ok(report)
    } else {
        Err(GradcheckError::Mismatch(report))
    }
}

/// The running figures of one input's comparisons.
struct Tally<'a> {
    opts: &'a GradcheckOptions,
    max_abs_error: f64,
    max_rel_error: f64,
    /// The worst comparison so far and its tolerance ratio.
    worst: Option<(f64, Location, Comparison)>,
    passed: bool,
}

impl<'a> Tally<'a> {
    fn new(opts: &'a GradcheckOptions) -> Self {
        Tally {
            opts,
            max_abs_error: 0.0,
            max_rel_error: 0.0,
            worst: None,
            passed: true,
        }
    }

    fn add(&mut self, at: impl FnOnce() -> Location, c: Comparison) {
        let (atol, rtol) = (self.opts.atol, self.opts.rtol);
        self.max_abs_error = max_error(self.max_abs_error, c.abs_error());
        self.max_rel_error = max_error(self.max_rel_error, c.rel_error(atol));
        self.passed &= c.passes(atol, rtol);
        let ratio = c.tolerance_ratio(atol, rtol);
        let worse = match &self.worst {
            None => true,
            Some((w, ..)) => !w.is_nan() && (ratio.is_nan() || ratio > *w),
        };
        if worse {
            self.worst = Some((ratio, at(), c));
        }
    }

    fn report(
        self,
        name: &str,
        shape: &[usize],
        checked: usize,
        projections: Vec<Comparison>,
    ) -> InputReport {
        InputReport {
            name: name.to_string(),
            shape: shape.to_vec(),
            checked,
            max_abs_error: self.max_abs_error,
            max_rel_error: self.max_rel_error,
            worst: self.worst.map(|(_, at, c)| (at, c)),
            projections,
            passed: self.passed,
        }
    }
}

fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for d in (0..shape.len()).rev() {
        idx[d] = i % shape[d].max(1);
        i /= shape[d].max(1);
    }
    idx
}

fn eval(f: &dyn Fn(&[Var]) -> Var, inputs: &[Tensor]) -> Vec<f64> {
    no_grad(|| {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::constant(t.clone())).collect();
        f(&vars).value().to_vec_f64()
    })
}

fn with_element(t: &Tensor, i: usize, delta: f64) -> Tensor {
    let mut v = t.to_vec_f64();
    v[i] += delta;
    Tensor::from_vec(v, t.shape())
}

fn with_direction(t: &Tensor, u: &[f64], scale: f64) -> Tensor {
    let v: Vec<f64> = t
        .to_vec_f64()
        .iter()
        .zip(u)
        .map(|(a, b)| a + scale * b)
        .collect();
    Tensor::from_vec(v, t.shape())
}

/// Analytic gradients of `Σ v ⊙ f(inputs)` with respect to every input.
fn analytic_vjp(f: &dyn Fn(&[Var]) -> Var, inputs: &[Tensor], v: &Tensor) -> Vec<Vec<f64>> {
    let vars: Vec<Var> = inputs.iter().map(|t| Var::param(t.clone())).collect();
    let y = f(&vars);
    let refs: Vec<&Var> = vars.iter().collect();
    let gs = if y.requires_grad() {
        grad(&y, &v.reshape(y.value().shape()), &refs)
    } else {
        vec![None; vars.len()]
    };
    gs.into_iter()
        .zip(inputs)
        .map(|(g, t)| {
            g.map(|g| g.to_vec_f64())
                .unwrap_or_else(|| vec![0.0; t.numel()])
        })
        .collect()
}

fn full_check(
    f: &dyn Fn(&[Var]) -> Var,
    names: &[String],
    inputs: &[Tensor],
    out_shape: &[usize],
    opts: &GradcheckOptions,
) -> Vec<InputReport> {
    let m: usize = out_shape.iter().product();
    // Analytic Jacobian rows, one backward pass per output element.
    let mut rows: Vec<Vec<Vec<f64>>> = Vec::with_capacity(m);
    for j in 0..m {
        let mut e = vec![0.0; m];
        e[j] = 1.0;
        rows.push(analytic_vjp(f, inputs, &Tensor::from_vec(e, &[m])));
    }
    let mut reports = Vec::with_capacity(inputs.len());
    for (k, (name, t)) in names.iter().zip(inputs).enumerate() {
        let mut tally = Tally::new(opts);
        for i in 0..t.numel() {
            let mut perturbed: Vec<Tensor> = inputs.to_vec();
            perturbed[k] = with_element(t, i, opts.eps);
            let plus = eval(f, &perturbed);
            perturbed[k] = with_element(t, i, -opts.eps);
            let minus = eval(f, &perturbed);
            for (j, row) in rows.iter().enumerate() {
                let c = Comparison {
                    analytic: row[k][i],
                    numeric: (plus[j] - minus[j]) / (2.0 * opts.eps),
                };
                let at = || Location::Element {
                    input: unravel(i, t.shape()),
                    output: unravel(j, out_shape),
                };
                tally.add(at, c);
            }
        }
        reports.push(tally.report(name, t.shape(), t.numel(), Vec::new()));
    }
    reports
}

fn fast_check(
    f: &dyn Fn(&[Var]) -> Var,
    names: &[String],
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Vec<InputReport> {
    let mut rng = Rng::new(opts.seed);
    let m = eval(f, inputs).len();
    let count = opts.projections.max(1);
    let mut projections: Vec<Vec<Comparison>> = vec![Vec::with_capacity(count); inputs.len()];
    for _ in 0..count {
        let v: Vec<f64> = (0..m).map(|_| rng.next_f64() * 2.0 - 1.0).collect();
        let grads = analytic_vjp(f, inputs, &Tensor::from_vec(v.clone(), &[m]));
        for (k, t) in inputs.iter().enumerate() {
            let mut u: Vec<f64> = (0..t.numel()).map(|_| rng.next_normal()).collect();
            let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
            u.iter_mut().for_each(|x| *x /= norm);
            let analytic: f64 = grads[k].iter().zip(&u).map(|(a, b)| a * b).sum();
            let mut perturbed: Vec<Tensor> = inputs.to_vec();
            perturbed[k] = with_direction(t, &u, opts.eps);
            let plus = eval(f, &perturbed);
            perturbed[k] = with_direction(t, &u, -opts.eps);
            let minus = eval(f, &perturbed);
            let numeric: f64 = plus
                .iter()
                .zip(&minus)
                .zip(&v)
                .map(|((p, q), w)| w * (p - q) / (2.0 * opts.eps))
                .sum();
            projections[k].push(Comparison { analytic, numeric });
        }
    }
    names
        .iter()
        .zip(inputs)
        .zip(projections)
        .map(|((name, t), projections)| {
            let mut tally = Tally::new(opts);
            for (p, c) in projections.iter().enumerate() {
                tally.add(|| Location::Projection(p), c.clone());
            }
            tally.report(name, t.shape(), projections.len(), projections)
        })
        .collect()
}

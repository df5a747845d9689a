//! Numeric audit of gradients: float64 central differences against the
//! analytic vector-Jacobian products. Every call returns a
//! [`GradcheckReport`], pass or fail: for each input, what was checked,
//! the largest absolute and relative errors, the worst entry (where,
//! analytic, numeric), the verdict and the evidence that decided it.
//! Printed, it is a table:
//!
//! ```text
//! gradcheck, full Jacobian, output [32, 32]: eps 1e-6, pass if |analytic − numeric| ≤ 1e-6·max(‖g‖, |numeric|) + 256·ε·F/eps (scale-free)
//! input  shape     checked  max abs err  max rel err  worst at             analytic      numeric       result
//! x      [32, 32]  1024     3.72e-3      9.90e-3      [7, 7] → out [7, 7]  -3.757497e-1  -3.720295e-1  FAIL
//! x: FAIL: consistent ratio 1.0100 over 1024 elements
//! ```
//!
//! # The rule
//!
//! [`GradcheckOptions::strict`] (the default, and the audit's) is
//! scale-free: an analytic value `a` passes against the numeric `n` when
//! `|a − n| ≤ rtol·max(‖g‖, |n|) + rounding·ε·F/eps` (rtol 1e-6, rounding
//! 256, [`Tolerance::STRICT`]), ‖g‖ the norm of the analytic gradient
//! the comparison projects (a row of the Jacobian, or the vector-Jacobian
//! product vᵀJ) and ε·F/eps the rounding of a central difference of
//! values of size F (see [`Comparison`]). Multiplying the function by a
//! weight, averaging it over more pixels or checking it on a larger input
//! scales both sides alike: none of them decides the verdict. "max rel
//! err" in the report is |a − n| / max(‖g‖, |n|).
//!
//! [`GradcheckOptions::pytorch`] is PyTorch's rule, `|a − n| ≤ atol +
//! rtol·|n|` with atol 1e-5 and rtol 1e-3 ([`Tolerance::PYTORCH`]): its
//! fixed atol passes any error below 1e-5, which is every error of a
//! gradient whose entries are below 1e-3 (a loss term averaged over a
//! 64×128 image, or under a weight of 0.01).
//!
//! # Kinks
//!
//! A kink (`abs`, `max`, a ReLU, a bilinear weight switching) within eps
//! of the point makes a central difference disagree with any gradient.
//! An input some of whose comparisons fail is examined before it is
//! failed (see the `evidence` module): a consistent ratio of analytic to
//! numeric (a rule wrong by a factor or a sign) fails (in fast mode, if it
//! stays as the step shrinks); in full mode so does disagreement at more
//! than a few elements; a step sweep (eps/2, eps/4, eps/16, eps/100) that
//! settles away from the analytic value fails; one that meets the
//! analytic value as the step shrinks (the disagreement halved at least,
//! and within the rule at the shorter step), or one that does not settle
//! where a point shifted by a few eps passes, is a kink. The
//! verdict ([`Verdict`]) names the evidence: `pass`, `kink: …`, or e.g.
//! `FAIL: consistent ratio 1.0100 over 3 projections`.
//!
//! # Full and fast mode
//!
//! Full mode ([`GradcheckOptions::strict`]) compares every entry of the
//! Jacobian: one backward pass per output element and two forward passes
//! per input element. It finds a rule wrong at a single element, and
//! names that element.
//!
//! Fast mode ([`GradcheckOptions::fast`]) compares, for each input and
//! each of `projections` (3) random v (uniform in [−1, 1] over the
//! output), the scalar vᵀJu: for the first along the analytic vᵀJ itself
//! (the largest projection there is, where a rule wrong by a factor shows
//! its full size), for the others along a random unit u. One backward and
//! two forward passes per projection, whatever the size. It names the
//! input but not the element, and it sees an error confined to one
//! element of n only through the share of u on that element (about
//! 1/√n): measured (`tests/gradcheck_report.rs`) on x² over a 32×32
//! input, output 32×32:
//!
//! | the backward rule | full mode | fast mode (3 projections) |
//! |---|---|---|
//! | 1 % too large everywhere | FAIL: consistent ratio 1.0100 | FAIL: consistent ratio 1.0100 |
//! | 1 % too large at element [7, 7] only | FAIL at [7, 7] | FAIL (rel err ~1e-5, against 1e-6) |
//! | 1 % too large at element [7, 7] of a 256×256 input | FAIL at [7, 7] | fails or passes with the share of u on it: not a check of one element |
//!
//! So use fast mode where full mode is too slow (a whole model's
//! parameters), and full mode on small inputs for each new rule.
//!
//! Neither mode can see an error that does not reach the output: the
//! check is of the function given. A wrong `exp` rule under
//! `x.exp().softmax(1).sum_all()` passes, since the sum of a softmax is
//! constant and both gradients are zero; check the op on an output that
//! depends on it (the softmax itself, or a weighted sum).

mod evidence;
mod report;
mod second_order;
mod tolerance;

pub use report::{CheckMode, Comparison, GradcheckReport, InputReport, Location, Verdict};
pub use second_order::{gradgradcheck, gradgradcheck_named, GradgradcheckError};
pub use tolerance::Tolerance;

use tensor::{DType, Rng, Tensor};

use crate::{grad, no_grad, Var};
use evidence::{judge, Measured, Probe};
use report::max_error;

/// How to check: the step, the tolerance, full or fast mode.
#[derive(Clone, Debug)]
pub struct GradcheckOptions {
    /// Step of central differences: (f(x + eps) − f(x − eps)) / 2eps.
    pub eps: f64,
    /// The rule a comparison passes by.
    pub tolerance: Tolerance,
    /// Check projections vᵀJu instead of the full Jacobian (for inputs
    /// too large to perturb one element at a time).
    pub fast: bool,
    /// Projections per input in fast mode.
    pub projections: usize,
    /// Seed of the random projections and of the shifted point.
    pub seed: u64,
}

impl Default for GradcheckOptions {
    /// [`GradcheckOptions::strict`]: full mode, the scale-free rule.
    fn default() -> Self {
        GradcheckOptions::strict()
    }
}

impl GradcheckOptions {
    /// The audit's check: full mode, eps 1e-6, [`Tolerance::STRICT`]
    /// (scale-free, rtol 1e-6).
    pub fn strict() -> Self {
        GradcheckOptions {
            eps: 1e-6,
            tolerance: Tolerance::STRICT,
            fast: false,
            projections: 3,
            seed: 0,
        }
    }

    /// Fast mode (three projections per input) with the strict rule.
    pub fn fast() -> Self {
        GradcheckOptions {
            fast: true,
            ..GradcheckOptions::strict()
        }
    }

    /// PyTorch's `gradcheck`: full mode, eps 1e-6, atol 1e-5, rtol 1e-3
    /// ([`Tolerance::PYTORCH`]), whose fixed atol lets any error below
    /// 1e-5 pass.
    pub fn pytorch() -> Self {
        GradcheckOptions {
            tolerance: Tolerance::PYTORCH,
            ..GradcheckOptions::strict()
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

/// `gradcheck failed for x, w: 'x': FAIL: … ` and the table.
fn mismatch_message(r: &GradcheckReport) -> String {
    let failed: Vec<&InputReport> = r.failures().collect();
    let names: Vec<&str> = failed.iter().map(|i| i.name.as_str()).collect();
    let mut s = format!("gradcheck failed for {}", names.join(", "));
    if let Some(first) = failed.first() {
        s += &format!(" ('{}': {})", first.name, first.verdict);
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
    check_order(1, f, names, inputs, opts)
}

/// [`check`], the report saying which derivative (`order`) `f` is.
fn check_order(
    order: usize,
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
    let measured = measure(f, inputs, &output_shape, opts);
    let reports = names
        .iter()
        .zip(inputs)
        .zip(measured)
        .enumerate()
        .map(|(k, ((name, t), m))| {
            let verdict = judge(f, inputs, k, &output_shape, &m, opts);
            summarise(name, t.shape(), &output_shape, &m, opts, verdict)
        })
        .collect();
    let report = GradcheckReport {
        order,
        mode: if opts.fast {
            CheckMode::Fast
        } else {
            CheckMode::Full
        },
        eps: opts.eps,
        tolerance: opts.tolerance,
        output_shape,
        inputs: reports,
    };
    if report.passed() {
        Ok(report)
    } else {
        Err(GradcheckError::Mismatch(report))
    }
}

/// Every comparison of every input, in full or fast mode.
fn measure(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    output_shape: &[usize],
    opts: &GradcheckOptions,
) -> Vec<Vec<Measured>> {
    if opts.fast {
        fast_check(f, inputs, opts)
    } else {
        full_check(f, inputs, output_shape, opts)
    }
}

/// The figures of one input's comparisons.
fn summarise(
    name: &str,
    shape: &[usize],
    output_shape: &[usize],
    measured: &[Measured],
    opts: &GradcheckOptions,
    verdict: Verdict,
) -> InputReport {
    let (mut max_abs_error, mut max_rel_error) = (0.0, 0.0);
    let mut worst: Option<(f64, &Measured)> = None;
    for m in measured {
        max_abs_error = max_error(max_abs_error, m.c.abs_error());
        max_rel_error = max_error(max_rel_error, m.c.rel_error());
        let ratio = m.c.tolerance_ratio(&opts.tolerance, opts.eps);
        let worse = match &worst {
            None => true,
            Some((w, _)) => !w.is_nan() && (ratio.is_nan() || ratio > *w),
        };
        if worse {
            worst = Some((ratio, m));
        }
    }
    let (checked, projections) = if opts.fast {
        (
            measured.len(),
            measured.iter().map(|m| m.c.clone()).collect(),
        )
    } else {
        (shape.iter().product(), Vec::new())
    };
    InputReport {
        name: name.to_string(),
        shape: shape.to_vec(),
        checked,
        max_abs_error,
        max_rel_error,
        worst: worst.map(|(_, m)| (m.probe.location(shape, output_shape), m.c.clone())),
        projections,
        verdict,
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

/// `t + scale·u` (u over every element).
fn moved(t: &Tensor, u: &[f64], scale: f64) -> Tensor {
    let v: Vec<f64> = t
        .to_vec_f64()
        .iter()
        .zip(u)
        .map(|(a, b)| a + scale * b)
        .collect();
    Tensor::from_vec(v, t.shape())
}

/// f at `inputs` with input `k` moved by `h·u` and by `−h·u`.
fn evaluate_pair(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    k: usize,
    u: &[f64],
    h: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut perturbed: Vec<Tensor> = inputs.to_vec();
    perturbed[k] = moved(&inputs[k], u, h);
    let plus = eval(f, &perturbed);
    perturbed[k] = moved(&inputs[k], u, -h);
    (plus, eval(f, &perturbed))
}

fn norm(x: &[f64]) -> f64 {
    x.iter().map(|a| a * a).sum::<f64>().sqrt()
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
    inputs: &[Tensor],
    out_shape: &[usize],
    opts: &GradcheckOptions,
) -> Vec<Vec<Measured>> {
    let m: usize = out_shape.iter().product();
    let values: Vec<f64> = eval(f, inputs).iter().map(|y| y.abs()).collect();
    // Analytic Jacobian rows, one backward pass per output element.
    let mut rows: Vec<Vec<Vec<f64>>> = Vec::with_capacity(m);
    for j in 0..m {
        let mut e = vec![0.0; m];
        e[j] = 1.0;
        rows.push(analytic_vjp(f, inputs, &Tensor::from_vec(e, &[m])));
    }
    let mut all = Vec::with_capacity(inputs.len());
    for (k, t) in inputs.iter().enumerate() {
        let scales: Vec<f64> = rows.iter().map(|row| norm(&row[k])).collect();
        let mut measured = Vec::with_capacity(t.numel() * m);
        for i in 0..t.numel() {
            let mut e = vec![0.0; t.numel()];
            e[i] = 1.0;
            let (plus, minus) = evaluate_pair(f, inputs, k, &e, opts.eps);
            for (j, row) in rows.iter().enumerate() {
                measured.push(Measured {
                    c: Comparison {
                        analytic: row[k][i],
                        numeric: (plus[j] - minus[j]) / (2.0 * opts.eps),
                        scale: scales[j],
                        value: values[j],
                    },
                    probe: Probe::Entry {
                        element: i,
                        output: j,
                    },
                });
            }
        }
        all.push(measured);
    }
    all
}

/// Projection `p` of input `k`: u along the analytic gradient `g` for the
/// first (the largest vᵀJu there is for this v, so a rule wrong by a
/// factor shows its full size), random for the others (so a rule wrong at
/// some elements only shows too).
fn direction(p: usize, g: &[f64], rng: &mut Rng) -> Vec<f64> {
    let along = norm(g);
    if p == 0 && along > 0.0 && along.is_finite() {
        return g.iter().map(|x| x / along).collect();
    }
    let mut u: Vec<f64> = g.iter().map(|_| rng.next_normal()).collect();
    let n = norm(&u).max(1e-300);
    u.iter_mut().for_each(|x| *x /= n);
    u
}

fn fast_check(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Vec<Vec<Measured>> {
    let mut rng = Rng::new(opts.seed);
    let at = eval(f, inputs);
    let m = at.len();
    let count = opts.projections.max(1);
    let mut all: Vec<Vec<Measured>> = (0..inputs.len())
        .map(|_| Vec::with_capacity(count))
        .collect();
    for p in 0..count {
        let v: Vec<f64> = (0..m).map(|_| rng.next_f64() * 2.0 - 1.0).collect();
        let value: f64 = v.iter().zip(&at).map(|(w, y)| (w * y).abs()).sum();
        let grads = analytic_vjp(f, inputs, &Tensor::from_vec(v.clone(), &[m]));
        for (k, g) in grads.iter().enumerate() {
            let u = direction(p, g, &mut rng);
            let analytic: f64 = g.iter().zip(&u).map(|(a, b)| a * b).sum();
            let (plus, minus) = evaluate_pair(f, inputs, k, &u, opts.eps);
            let numeric = evidence::project(&v, &plus, &minus, opts.eps);
            all[k].push(Measured {
                c: Comparison {
                    analytic,
                    numeric,
                    scale: norm(g),
                    value,
                },
                probe: Probe::Projection {
                    index: p,
                    u,
                    v: v.clone(),
                },
            });
        }
    }
    all
}

//! What decides the verdict of an input some of whose comparisons failed:
//! a wrong rule or a kink of the function within the step.
//!
//! In order, the first that applies:
//! 1. a NaN fails;
//! 2. a consistent ratio fails: one factor r explains every comparison
//!    (|analytic − r·numeric| within the allowance, r fitted by least
//!    squares to the failing ones, of which there are at least two), as a
//!    rule wrong by a factor or a sign gives and a kink does not; in fast
//!    mode only if it stays as the step shrinks (the sweep of 4): a ratio
//!    that fades, every failing projection meeting the analytic value, was
//!    the kinks of a whole network pulling three projections alike;
//! 3. in full mode, disagreement at more than max(3, 1 %) of the elements
//!    fails (a kink is local);
//! 4. a step sweep of each failing comparison, central differences at
//!    eps/2 and eps/4, then eps/16 and eps/100: if they meet the analytic
//!    value (at eps/4, or extrapolated to step 0 at first or second order,
//!    or at eps/16 or eps/100: within the allowance at that step and at
//!    most half the disagreement at eps) everywhere, the disagreement was
//!    a kink or curvature within the longer step; if one settles (eps/2
//!    and eps/4 agree within the allowance) away from the analytic value
//!    and does not meet it at the shorter steps either, that is the
//!    derivative and the rule is wrong;
//! 5. otherwise (central differences that do not settle) the input is
//!    checked again at a point shifted by 3–4 eps per element: a kink
//!    moves off, a wrong rule fails again.

use std::collections::HashMap;

use tensor::{Rng, Tensor};

use super::report::{Comparison, Location, Verdict};
use super::tolerance::Tolerance;
use super::{evaluate_pair, measure, moved, unravel, GradcheckOptions};
use crate::Var;

/// How a comparison was made, to make it again with another step.
pub(super) enum Probe {
    /// Full mode: ∂output / ∂element (flat indices).
    Entry { element: usize, output: usize },
    /// Fast mode: vᵀJu, projection `index`.
    Projection {
        index: usize,
        u: Vec<f64>,
        v: Vec<f64>,
    },
}

impl Probe {
    pub(super) fn location(&self, in_shape: &[usize], out_shape: &[usize]) -> Location {
        match self {
            Probe::Entry { element, output } => Location::Element {
                input: unravel(*element, in_shape),
                output: unravel(*output, out_shape),
            },
            Probe::Projection { index, .. } => Location::Projection(*index),
        }
    }
}

/// One comparison and how it was made.
pub(super) struct Measured {
    pub c: Comparison,
    pub probe: Probe,
}

/// vᵀ(plus − minus) / 2h.
pub(super) fn project(v: &[f64], plus: &[f64], minus: &[f64], h: f64) -> f64 {
    plus.iter()
        .zip(minus)
        .zip(v)
        .map(|((p, q), w)| w * (p - q) / (2.0 * h))
        .sum()
}

/// Central differences of input `k` at other steps (pairs of evaluations
/// per element kept, for the entries of one element).
struct Sweeper<'a> {
    f: &'a dyn Fn(&[Var]) -> Var,
    inputs: &'a [Tensor],
    k: usize,
    pairs: HashMap<(usize, u32), (Vec<f64>, Vec<f64>)>,
}

impl Sweeper<'_> {
    /// The numeric value of `probe` at step eps / `divisor`.
    fn numeric(&mut self, probe: &Probe, eps: f64, divisor: u32) -> f64 {
        let h = eps / f64::from(divisor);
        match probe {
            Probe::Entry { element, output } => {
                let (f, inputs, k) = (self.f, self.inputs, self.k);
                let (plus, minus) = self.pairs.entry((*element, divisor)).or_insert_with(|| {
                    let mut e = vec![0.0; inputs[k].numel()];
                    e[*element] = 1.0;
                    evaluate_pair(f, inputs, k, &e, h)
                });
                (plus[*output] - minus[*output]) / (2.0 * h)
            }
            Probe::Projection { u, v, .. } => {
                let (plus, minus) = evaluate_pair(self.f, self.inputs, self.k, u, h);
                project(v, &plus, &minus, h)
            }
        }
    }
}

#[derive(PartialEq)]
enum Outcome {
    /// Meets the analytic value as the step shrinks.
    Meets,
    /// Settles away from it.
    Settles,
    /// Neither.
    Wanders,
}

struct Swept<'a> {
    m: &'a Measured,
    /// Numeric values at eps / each divisor of `DIVISORS`, as far as the
    /// sweep went.
    n: Vec<(u32, f64)>,
    outcome: Outcome,
}

/// The steps of the sweep: eps/2 and eps/4 (a kink within eps, or one
/// settled derivative), then eps/16 and eps/100 where those did not meet
/// the analytic value. A parameter upstream of a whole network crosses
/// many leaky ReLUs within eps (every activation moves), and their
/// disagreement fades only at steps of eps/10 to eps/100 (measured:
/// `trunk.stem.conv.weight` of the tiny preset, 3e-4 of the gradient at
/// eps 1e-6, 8e-5 at 1e-7, 1.5e-7 at 1e-8).
const DIVISORS: [u32; 4] = [2, 4, 16, 100];

/// Whether `n`, the numeric value at step `h`, meets the analytic value
/// of `m`: within the allowance at `h` and at most half the disagreement
/// at eps (a wrong rule's disagreement does not shrink with the step, so
/// it never meets; only one below the allowance at `h` and below half of
/// a kink's disagreement at eps could hide behind one).
fn meets(m: &Measured, n: f64, tol: &Tolerance, h: f64) -> bool {
    let at = Comparison {
        numeric: n,
        ..m.c.clone()
    };
    let d = (m.c.analytic - n).abs();
    d <= tol.allowance(&at, h) && d <= 0.5 * m.c.abs_error()
}

fn sweep<'a>(sweeper: &mut Sweeper, m: &'a Measured, tol: &Tolerance, eps: f64) -> Swept<'a> {
    let mut n = vec![(1, m.c.numeric)];
    for d in &DIVISORS[..2] {
        n.push((*d, sweeper.numeric(&m.probe, eps, *d)));
    }
    let (n2, n4) = (n[1].1, n[2].1);
    // Meeting the analytic value needs the disagreement to shrink (to half
    // of that at eps at least), not only to fall within the allowance at
    // eps/4, whose rounding part is four times that at eps: a wrong rule
    // whose error lies between the two does not converge.
    let h4 = eps / 4.0;
    if [n4, 2.0 * n4 - n2, (4.0 * n4 - n2) / 3.0]
        .iter()
        .any(|x| meets(m, *x, tol, h4))
    {
        return Swept {
            m,
            n,
            outcome: Outcome::Meets,
        };
    }
    for d in &DIVISORS[2..] {
        let x = sweeper.numeric(&m.probe, eps, *d);
        n.push((*d, x));
        if meets(m, x, tol, eps / f64::from(*d)) {
            return Swept {
                m,
                n,
                outcome: Outcome::Meets,
            };
        }
    }
    let settled = Comparison {
        numeric: n4,
        ..m.c.clone()
    };
    let outcome = if (n2 - n4).abs() <= tol.allowance(&settled, h4) {
        Outcome::Settles
    } else {
        Outcome::Wanders
    };
    Swept { m, n, outcome }
}

/// `1.0100`, or more digits for a ratio within 1e-3 of 1.
fn ratio_text(r: f64) -> String {
    if (r - 1.0).abs() >= 1e-3 {
        format!("{r:.4}")
    } else {
        format!("{r:.7}")
    }
}

/// The factor r with analytic = r·numeric for every comparison, and how
/// many failing comparisons it rests on (at least two: a single one says
/// nothing of a ratio, and a comparison that passes cannot tell r from 1).
fn consistent_ratio(measured: &[Measured], tol: &Tolerance, eps: f64) -> Option<(f64, usize)> {
    let failing: Vec<&Comparison> = measured
        .iter()
        .map(|m| &m.c)
        .filter(|c| !c.passes(tol, eps))
        .collect();
    let an: f64 = failing.iter().map(|c| c.analytic * c.numeric).sum();
    let nn: f64 = failing.iter().map(|c| c.numeric * c.numeric).sum();
    if failing.len() < 2 || nn == 0.0 {
        return None;
    }
    let r = an / nn;
    let explained = measured
        .iter()
        .all(|m| (m.c.analytic - r * m.c.numeric).abs() <= tol.allowance(&m.c, eps));
    explained.then_some((r, failing.len()))
}

fn values(s: &Swept) -> String {
    let steps: Vec<String> =
        s.n.iter()
            .map(|(d, _)| {
                if *d == 1 {
                    "eps".to_string()
                } else {
                    format!("eps/{d}")
                }
            })
            .collect();
    let numeric: Vec<String> = s.n.iter().map(|(_, x)| format!("{x:.6e}")).collect();
    format!(
        "numeric {} at {}; analytic {:.6e}",
        numeric.join(", "),
        steps.join(", "),
        s.m.c.analytic
    )
}

/// Whether input `k` passes every comparison at a point shifted by 3–4
/// eps per element (the other inputs where they are).
fn passes_shifted(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    k: usize,
    output_shape: &[usize],
    opts: &GradcheckOptions,
) -> bool {
    let mut rng = Rng::new(opts.seed.wrapping_add(0x5eed + k as u64));
    let shift: Vec<f64> = (0..inputs[k].numel())
        .map(|_| {
            let size = 3.0 + rng.next_f64();
            if rng.next_f64() < 0.5 {
                -size
            } else {
                size
            }
        })
        .collect();
    let mut point = inputs.to_vec();
    point[k] = moved(&inputs[k], &shift, opts.eps);
    let alone = |v: &[Var]| {
        let mut all: Vec<Var> = point.iter().map(|t| Var::constant(t.clone())).collect();
        all[k] = v[0].clone();
        f(&all)
    };
    measure(&alone, &point[k..=k], output_shape, opts)[0]
        .iter()
        .all(|m| m.c.passes(&opts.tolerance, opts.eps))
}

/// The verdict of input `k` from its comparisons `measured`.
pub(super) fn judge(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    k: usize,
    output_shape: &[usize],
    measured: &[Measured],
    opts: &GradcheckOptions,
) -> Verdict {
    let (tol, eps) = (&opts.tolerance, opts.eps);
    let failing: Vec<&Measured> = measured.iter().filter(|m| !m.c.passes(tol, eps)).collect();
    if failing.is_empty() {
        return Verdict::Pass;
    }
    if measured
        .iter()
        .any(|m| m.c.analytic.is_nan() || m.c.numeric.is_nan())
    {
        return Verdict::Fail("NaN among the analytic or numeric values".into());
    }
    let unit = if opts.fast { "projections" } else { "elements" };
    let mut sweeper = Sweeper {
        f,
        inputs,
        k,
        pairs: HashMap::new(),
    };
    let location = |s: &Swept| {
        let shape = inputs[k].shape();
        s.m.probe.location(shape, output_shape).to_string()
    };
    if let Some((r, over)) = consistent_ratio(measured, tol, eps) {
        let ratio = format!("consistent ratio {} over {over} {unit}", ratio_text(r));
        // Three projections of a parameter upstream of a whole network can
        // share a ratio by chance, when the kinks within eps pull all three
        // the same way (seen at 1 − 3e-5): in fast mode a ratio stands when
        // it stays as the step shrinks, as a wrong rule's does. A kink's
        // fades: every failing projection then meets the analytic value.
        // (The first projection that does not meet decides: a wrong
        // rule's costs one sweep.)
        if opts.fast {
            let worst = sweep(&mut sweeper, failing[0], tol, eps);
            if worst.outcome == Outcome::Meets
                && failing[1..]
                    .iter()
                    .all(|m| sweep(&mut sweeper, m, tol, eps).outcome == Outcome::Meets)
            {
                return Verdict::Kink(format!(
                    "{ratio} at eps, which fades as the step shrinks: the central differences meet the analytic value (at {}: {})",
                    location(&worst),
                    values(&worst)
                ));
            }
        }
        return Verdict::Fail(ratio);
    }
    let (bad, of) = if opts.fast {
        (failing.len(), measured.len())
    } else {
        let mut elements: Vec<usize> = failing
            .iter()
            .filter_map(|m| match m.probe {
                Probe::Entry { element, .. } => Some(element),
                Probe::Projection { .. } => None,
            })
            .collect();
        elements.dedup();
        (elements.len(), inputs[k].numel())
    };
    if !opts.fast && bad > (of / 100).max(3) {
        return Verdict::Fail(format!(
            "{bad} of {of} elements disagree, with no consistent ratio: more than the few of a kink"
        ));
    }
    let spread = format!("{bad} of {of} {unit} disagree, with no consistent ratio");
    let swept: Vec<Swept> = failing
        .iter()
        .map(|m| sweep(&mut sweeper, m, tol, eps))
        .collect();
    if let Some(s) = swept.iter().find(|s| s.outcome == Outcome::Settles) {
        return Verdict::Fail(format!(
            "central differences settle away from the analytic value as the step shrinks (at {}: {})",
            location(s),
            values(s)
        ));
    }
    let worst = &swept[0];
    if swept.iter().all(|s| s.outcome == Outcome::Meets) {
        return Verdict::Kink(format!(
            "{spread}; as the step shrinks the central differences meet the analytic value (at {}: {})",
            location(worst),
            values(worst)
        ));
    }
    let wanders = swept
        .iter()
        .find(|s| s.outcome == Outcome::Wanders)
        .expect("neither all meet nor one settles");
    let unsettled = format!(
        "central differences do not settle as the step shrinks (at {}: {})",
        location(wanders),
        values(wanders)
    );
    if passes_shifted(f, inputs, k, output_shape, opts) {
        Verdict::Kink(format!(
            "{spread}; {unsettled}, and the check passes at a point shifted by 3–4 eps"
        ))
    } else {
        Verdict::Fail(format!(
            "{unsettled}, and the check fails again at a point shifted by 3–4 eps"
        ))
    }
}

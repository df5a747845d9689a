//! What a gradcheck found, input by input, pass or fail: plain public
//! fields (serialisable with serde) and a `Display` table.

use std::fmt;

use serde::Serialize;

use super::tolerance::{number, Tolerance};

/// Full Jacobian or random projections.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckMode {
    /// Every element of every input perturbed; every Jacobian entry compared.
    Full,
    /// Projections vᵀJu per input (see [`GradcheckOptions::fast`](super::GradcheckOptions::fast)).
    Fast,
}

/// Where a comparison was made.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Location {
    /// Full mode: the Jacobian entry ∂output\[output\] / ∂input\[input\]
    /// (multi-indices).
    Element {
        /// The input element perturbed.
        input: Vec<usize>,
        /// The output element compared.
        output: Vec<usize>,
    },
    /// Fast mode: the projection of that number (0-based).
    Projection(usize),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Element { input, output } => write!(f, "{input:?} → out {output:?}"),
            Location::Projection(p) => write!(f, "projection {p}"),
        }
    }
}

/// One comparison: the analytic value (backward) and the numeric one
/// (central differences), with the two sizes a scale-free tolerance is
/// relative to.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// From the backward rules: an entry of the Jacobian, or vᵀJu.
    pub analytic: f64,
    /// From central differences.
    pub numeric: f64,
    /// ‖g‖, the norm of the analytic gradient this comparison projects:
    /// in full mode the row of the Jacobian (output element, this input),
    /// in fast mode the vector-Jacobian product vᵀJ over this input (u is
    /// a unit vector, so |vᵀJu| ≤ ‖g‖).
    pub scale: f64,
    /// F, the size of the function's values the central difference
    /// subtracts: |f_j(x)| in full mode, Σ_j |v_j|·|f_j(x)| in fast mode.
    /// Their rounding, about ε·F, divided by the step, is the rounding of
    /// the numeric value.
    pub value: f64,
}

impl Comparison {
    /// |analytic − numeric|.
    pub fn abs_error(&self) -> f64 {
        (self.analytic - self.numeric).abs()
    }

    /// |analytic − numeric| / max(‖g‖, |numeric|): the error relative to
    /// the gradient the comparison projects (so that a projection or an
    /// entry near zero by chance does not read as a large error), 0 when
    /// the error is 0.
    pub fn rel_error(&self) -> f64 {
        quotient(self.abs_error(), self.scale.max(self.numeric.abs()))
    }

    /// The error as a fraction of what `tolerance` allows at step `eps`:
    /// it passes when this is at most 1.
    pub fn tolerance_ratio(&self, tolerance: &Tolerance, eps: f64) -> f64 {
        quotient(self.abs_error(), tolerance.allowance(self, eps))
    }

    /// Within the tolerance (false when either value is NaN).
    pub fn passes(&self, tolerance: &Tolerance, eps: f64) -> bool {
        self.abs_error() <= tolerance.allowance(self, eps)
    }
}

/// `num / den`, 0 when `num` is 0 (a zero error against a zero tolerance).
fn quotient(num: f64, den: f64) -> f64 {
    if num == 0.0 {
        0.0
    } else {
        num / den
    }
}

/// The largest of two errors, NaN if either is (a NaN must not hide).
pub(super) fn max_error(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// An input's verdict and the evidence that decided it.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "verdict", content = "evidence")]
pub enum Verdict {
    /// Every comparison within the tolerance.
    Pass,
    /// Some comparisons outside the tolerance, and the evidence says a
    /// kink (or the curvature) of the function within the step, not the
    /// gradient: no consistent ratio, few elements, and central
    /// differences that meet the analytic value as the step shrinks (or
    /// that do not settle, where a point shifted by a few steps passes).
    Kink(String),
    /// The gradient is wrong; the evidence says why (a consistent ratio,
    /// central differences that settle away from the analytic value, a
    /// failure again at a shifted point, a NaN).
    Fail(String),
}

impl Verdict {
    /// Not a failure.
    pub fn passed(&self) -> bool {
        !matches!(self, Verdict::Fail(_))
    }
}

impl fmt::Display for Verdict {
    /// `pass`, `kink: …` or `FAIL: …`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Verdict::Pass => f.write_str("pass"),
            Verdict::Kink(e) => write!(f, "kink: {e}"),
            Verdict::Fail(e) => write!(f, "FAIL: {e}"),
        }
    }
}

/// The figures of one input.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InputReport {
    /// The name given (`gradcheck_named`), else `input 0`, `input 1`, …
    pub name: String,
    /// The input's shape.
    pub shape: Vec<usize>,
    /// Elements perturbed (full mode) or projections checked (fast mode).
    pub checked: usize,
    /// Largest |analytic − numeric| over the entries (or projections).
    pub max_abs_error: f64,
    /// Largest [`Comparison::rel_error`]: |analytic − numeric| divided by
    /// max(‖g‖, |numeric|).
    pub max_rel_error: f64,
    /// The comparison with the largest [`Comparison::tolerance_ratio`] (a NaN
    /// first), and where it was made; None when nothing was compared (an
    /// empty input or output).
    pub worst: Option<(Location, Comparison)>,
    /// Fast mode: every projection's vᵀJu, in order; empty in full mode.
    pub projections: Vec<Comparison>,
    /// Pass, kink or fail, with the evidence.
    pub verdict: Verdict,
}

impl InputReport {
    /// Passed, or failed only where the evidence showed a kink.
    pub fn passed(&self) -> bool {
        self.verdict.passed()
    }
}

/// What [`gradcheck`](super::gradcheck) found, for every input.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GradcheckReport {
    /// The derivative checked: 1 for [`gradcheck`](super::gradcheck) (the
    /// gradient), 2 for [`gradgradcheck`](super::gradgradcheck) (the
    /// gradient of the gradient).
    pub order: usize,
    /// Full Jacobian or projections.
    pub mode: CheckMode,
    /// The step of the central differences.
    pub eps: f64,
    /// The rule comparisons were judged by.
    pub tolerance: Tolerance,
    /// The shape of the checked function's output.
    pub output_shape: Vec<usize>,
    /// One report per input, in the order given.
    pub inputs: Vec<InputReport>,
}

impl GradcheckReport {
    /// Every input passed (a kink with its evidence passes).
    pub fn passed(&self) -> bool {
        self.inputs.iter().all(InputReport::passed)
    }

    /// The inputs that failed.
    pub fn failures(&self) -> impl Iterator<Item = &InputReport> {
        self.inputs.iter().filter(|i| !i.passed())
    }

    /// The header line: mode, output shape, step and rule.
    pub fn header(&self) -> String {
        let mode = match self.mode {
            CheckMode::Full => "full Jacobian",
            CheckMode::Fast => "fast (projections vᵀJu)",
        };
        let check = if self.order == 2 {
            "gradgradcheck (second order; grad_output is the output cotangent)"
        } else {
            "gradcheck"
        };
        format!(
            "{check}, {mode}, output {:?}: eps {}, {}",
            self.output_shape,
            number(self.eps),
            self.tolerance
        )
    }
}

fn sci(x: f64, digits: usize) -> String {
    format!("{x:.digits$e}")
}

impl fmt::Display for GradcheckReport {
    /// The header, then one row per input (`max rel err` is
    /// |analytic − numeric| / max(‖g‖, |numeric|)); below it each verdict
    /// that is not a plain pass with its evidence and, in fast mode, each
    /// input's projection errors.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.header())?;
        let header = [
            "input",
            "shape",
            "checked",
            "max abs err",
            "max rel err",
            "worst at",
            "analytic",
            "numeric",
            "result",
        ];
        let rows: Vec<[String; 9]> = self
            .inputs
            .iter()
            .map(|i| {
                let (at, analytic, numeric) = match &i.worst {
                    Some((at, c)) => (at.to_string(), sci(c.analytic, 6), sci(c.numeric, 6)),
                    None => ("-".into(), "-".into(), "-".into()),
                };
                [
                    i.name.clone(),
                    format!("{:?}", i.shape),
                    match self.mode {
                        CheckMode::Full => i.checked.to_string(),
                        CheckMode::Fast => format!("{} proj.", i.checked),
                    },
                    sci(i.max_abs_error, 2),
                    sci(i.max_rel_error, 2),
                    at,
                    analytic,
                    numeric,
                    match i.verdict {
                        Verdict::Pass => "PASS",
                        Verdict::Kink(_) => "kink",
                        Verdict::Fail(_) => "FAIL",
                    }
                    .into(),
                ]
            })
            .collect();
        let mut widths = header.map(|h| h.chars().count());
        for row in &rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        let line = |f: &mut fmt::Formatter<'_>, cells: &[&str]| -> fmt::Result {
            let padded: Vec<String> = cells
                .iter()
                .zip(widths)
                .map(|(c, w)| format!("{c:<w$}"))
                .collect();
            writeln!(f, "{}", padded.join("  ").trim_end())
        };
        line(f, &header)?;
        for row in &rows {
            line(f, &row.each_ref().map(|s| s.as_str()))?;
        }
        for i in self.inputs.iter().filter(|i| i.verdict != Verdict::Pass) {
            writeln!(f, "{}: {}", i.name, i.verdict)?;
        }
        if self.mode == CheckMode::Fast {
            for i in &self.inputs {
                let errors: Vec<String> = i
                    .projections
                    .iter()
                    .map(|p| sci(p.abs_error(), 2))
                    .collect();
                writeln!(
                    f,
                    "{}: |analytic − numeric| per projection: {}",
                    i.name,
                    errors.join(", ")
                )?;
            }
        }
        Ok(())
    }
}

//! What a gradcheck found, input by input, pass or fail: plain public
//! fields (serialisable with serde) and a `Display` table.

use std::fmt;

use serde::Serialize;

/// Full Jacobian or random projections.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckMode {
    /// Every element of every input perturbed; every Jacobian entry compared.
    Full,
    /// Random projections vᵀJu per input (see [`GradcheckOptions::fast`](super::GradcheckOptions::fast)).
    Fast,
}

/// Where the worst comparison of an input was made.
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
/// (central differences).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// From the backward rules: an entry of the Jacobian, or vᵀJu.
    pub analytic: f64,
    /// From central differences.
    pub numeric: f64,
}

impl Comparison {
    /// |analytic − numeric|.
    pub fn abs_error(&self) -> f64 {
        (self.analytic - self.numeric).abs()
    }

    /// |analytic − numeric| / max(|numeric|, atol): the relative error
    /// where the numeric value exceeds `atol`, the absolute error in units
    /// of `atol` below it (so that rounding noise around a zero derivative
    /// does not read as a 100 % error). With `rtol` ≤ 1, a comparison
    /// passes if this is at most `rtol` and fails only if it exceeds it.
    pub fn rel_error(&self, atol: f64) -> f64 {
        quotient(self.abs_error(), self.numeric.abs().max(atol))
    }

    /// The error as a fraction of what the tolerances allow,
    /// |a − n| / (atol + rtol·|n|): it passes when this is at most 1.
    pub fn tolerance_ratio(&self, atol: f64, rtol: f64) -> f64 {
        quotient(self.abs_error(), atol + rtol * self.numeric.abs())
    }

    /// Within the tolerances (false when either value is NaN).
    pub fn passes(&self, atol: f64, rtol: f64) -> bool {
        self.abs_error() <= atol + rtol * self.numeric.abs()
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
    /// Largest [`Comparison::rel_error`].
    pub max_rel_error: f64,
    /// The comparison with the largest [`Comparison::tolerance_ratio`] (a NaN
    /// first), and where it was made; None when nothing was compared (an
    /// empty input or output).
    pub worst: Option<(Location, Comparison)>,
    /// Fast mode: every projection's vᵀJu, in order; empty in full mode.
    pub projections: Vec<Comparison>,
    /// Every comparison of this input within the tolerances.
    pub passed: bool,
}

/// What [`gradcheck`](super::gradcheck) found, for every input.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GradcheckReport {
    /// Full Jacobian or projections.
    pub mode: CheckMode,
    /// The perturbation of the central differences.
    pub eps: f64,
    /// Absolute tolerance: a comparison passes when
    /// |analytic − numeric| ≤ atol + rtol·|numeric|.
    pub atol: f64,
    /// Relative tolerance (see `atol`).
    pub rtol: f64,
    /// The shape of the checked function's output.
    pub output_shape: Vec<usize>,
    /// One report per input, in the order given.
    pub inputs: Vec<InputReport>,
}

impl GradcheckReport {
    /// Every input passed.
    pub fn passed(&self) -> bool {
        self.inputs.iter().all(|i| i.passed)
    }

    /// The inputs that failed.
    pub fn failures(&self) -> impl Iterator<Item = &InputReport> {
        self.inputs.iter().filter(|i| !i.passed)
    }
}

fn sci(x: f64, digits: usize) -> String {
    format!("{x:.digits$e}")
}

impl fmt::Display for GradcheckReport {
    /// A header with the mode and tolerances, then one row per input; in
    /// fast mode, each input's projection errors below the table.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mode = match self.mode {
            CheckMode::Full => "full Jacobian".to_string(),
            CheckMode::Fast => "fast (random projections vᵀJu)".to_string(),
        };
        writeln!(
            f,
            "gradcheck, {mode}, output {:?}: eps {:e}, pass if |analytic − numeric| ≤ {:e} + {:e}·|numeric|",
            self.output_shape, self.eps, self.atol, self.rtol
        )?;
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
                    if i.passed { "PASS" } else { "FAIL" }.into(),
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

//! How much disagreement between an analytic and a numeric value a check
//! allows: scale-free (the audit's rule) or PyTorch's fixed tolerances.

use std::fmt;

use serde::Serialize;

use super::report::Comparison;

/// The rule a comparison is judged by.
#[derive(Copy, Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "rule")]
pub enum Tolerance {
    /// Scale-free: `|a − n| ≤ rtol·max(‖g‖, |n|) + rounding·ε·F / eps`,
    /// where ‖g‖ is the norm of the analytic gradient the comparison
    /// projects (see [`Comparison::scale`]), ε = 2⁻⁵² and F the size of
    /// the function's values the central difference subtracts (see
    /// [`Comparison::value`]): the second part is the rounding of a
    /// central difference. Both parts grow and shrink with the function,
    /// so a weight, an average over pixels or the size of the input does
    /// not decide the verdict.
    ScaleFree {
        /// Tolerance relative to the gradient's norm.
        rtol: f64,
        /// Rounding allowance, in units of ε·F / eps.
        rounding: f64,
    },
    /// PyTorch's rule: `|a − n| ≤ atol + rtol·|n|`. The absolute part is
    /// fixed, so once the values compared are small against `atol` (a
    /// term under a small weight, a mean over many pixels, a projection
    /// onto a large input) any error below `atol` passes.
    Pytorch {
        /// Absolute tolerance.
        atol: f64,
        /// Tolerance relative to |numeric|.
        rtol: f64,
    },
}

impl Tolerance {
    /// The audit's rule: scale-free, `rtol` 1e-6, `rounding` 256.
    ///
    /// A gradient 0.1 % off fails it on every comparison along its own
    /// direction. Central differences of float64 at eps 1e-6 meet it with
    /// room: truncation ~eps²·|f‴| is 1e-12 of the gradient for functions
    /// of moderate curvature, and the rounding of a network's loss, summed
    /// over 10⁴–10⁶ values, stays under 256 ε·F.
    pub const STRICT: Tolerance = Tolerance::ScaleFree {
        rtol: 1e-6,
        rounding: 256.0,
    };

    /// PyTorch's `gradcheck` defaults: atol 1e-5, rtol 1e-3.
    pub const PYTORCH: Tolerance = Tolerance::Pytorch {
        atol: 1e-5,
        rtol: 1e-3,
    };

    /// The largest |analytic − numeric| allowed for `c`, its numeric value
    /// taken with step `eps`.
    pub fn allowance(&self, c: &Comparison, eps: f64) -> f64 {
        match *self {
            Tolerance::ScaleFree { rtol, rounding } => {
                rtol * c.scale.max(c.numeric.abs()) + rounding * f64::EPSILON * c.value / eps
            }
            Tolerance::Pytorch { atol, rtol } => atol + rtol * c.numeric.abs(),
        }
    }
}

/// A tolerance as a person writes it: `1e-6`, `2.5e-8`, `256`.
pub(crate) fn number(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    if (1.0..1e4).contains(&x.abs()) && x.fract() == 0.0 {
        return format!("{x}");
    }
    let s = format!("{x:.3e}");
    let (mantissa, exp) = s.split_once('e').expect("{:e} has an exponent");
    let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
    format!("{mantissa}e{exp}")
}

impl fmt::Display for Tolerance {
    /// `pass if |analytic − numeric| ≤ 1e-6·max(‖g‖, |numeric|) + 256·ε·F/eps`
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Tolerance::ScaleFree { rtol, rounding } => write!(
                f,
                "pass if |analytic − numeric| ≤ {}·max(‖g‖, |numeric|) + {}·ε·F/eps (scale-free)",
                number(rtol),
                number(rounding)
            ),
            Tolerance::Pytorch { atol, rtol } => write!(
                f,
                "pass if |analytic − numeric| ≤ {} + {}·|numeric| (PyTorch's rule)",
                number(atol),
                number(rtol)
            ),
        }
    }
}

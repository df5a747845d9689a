//! The table `audit` prints (and its JSON): one row per input of each
//! check, or per gradient compared across precisions.

use std::fmt;

use autograd::{CheckMode, GradcheckOptions, Location, Verdict};
use dispsegnet::audit::Check;
use serde::Serialize;
use serde_json::json;
use tensor::{DType, Tensor};

/// How far a float32 gradient lies from the float64 one.
#[derive(Clone, Debug, Serialize)]
pub struct Distance {
    pub function: String,
    pub input: String,
    pub elements: usize,
    /// max |g32 − g64|.
    pub max_abs: f64,
    /// ‖g32 − g64‖ / ‖g64‖ (0 where both are 0).
    pub rel: f64,
}

impl Distance {
    pub fn between(function: String, input: &str, f32: &Tensor, f64: &Tensor) -> Distance {
        let a = f32.to_dtype(DType::F64).to_vec_f64();
        let b = f64.to_vec_f64();
        let (mut max_abs, mut diff2, mut ref2) = (0.0f64, 0.0, 0.0);
        for (x, y) in a.iter().zip(&b) {
            max_abs = max_abs.max((x - y).abs());
            diff2 += (x - y) * (x - y);
            ref2 += y * y;
        }
        let rel = if diff2 == 0.0 {
            0.0
        } else {
            (diff2 / ref2).sqrt()
        };
        Distance {
            function,
            input: input.to_string(),
            elements: b.len(),
            max_abs,
            rel,
        }
    }
}

pub enum Table {
    Checks {
        header: String,
        opts: GradcheckOptions,
        checks: Vec<Check>,
    },
    Distances {
        header: String,
        rows: Vec<Distance>,
    },
}

impl Table {
    pub fn checks(header: String, opts: &GradcheckOptions, checks: Vec<Check>) -> Table {
        Table::Checks {
            header,
            opts: opts.clone(),
            checks,
        }
    }

    pub fn distances(header: String, rows: Vec<Distance>) -> Table {
        Table::Distances { header, rows }
    }

    /// Every check passed (a comparison of precisions is not judged).
    pub fn passed(&self) -> bool {
        match self {
            Table::Checks { checks, .. } => checks.iter().all(Check::passed),
            Table::Distances { .. } => true,
        }
    }

    pub fn json(&self) -> serde_json::Value {
        match self {
            Table::Checks {
                header,
                opts,
                checks,
            } => json!({
                "audit": header,
                "precision": "f64",
                "mode": if opts.fast { "fast" } else { "full" },
                "eps": opts.eps,
                "tolerance": opts.tolerance,
                "projections": opts.projections,
                "passed": self.passed(),
                "checks": checks,
            }),
            Table::Distances { header, rows } => json!({
                "audit": header,
                "precision": "f32 against f64",
                "distances": rows,
            }),
        }
    }
}

fn sci(x: f64) -> String {
    format!("{x:.2e}")
}

/// Column widths of rows of cells, the first `left` columns left-aligned.
fn write_rows(f: &mut fmt::Formatter<'_>, rows: &[Vec<String>], left: usize) -> fmt::Result {
    let cols = rows.first().map_or(0, Vec::len);
    let width: Vec<usize> = (0..cols)
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    for r in rows {
        let cells: Vec<String> = r
            .iter()
            .zip(&width)
            .enumerate()
            .map(|(c, (s, w))| {
                if c < left {
                    format!("{s:<w$}")
                } else {
                    format!("{s:>w$}")
                }
            })
            .collect();
        writeln!(f, "{}", cells.join("  ").trim_end())?;
    }
    Ok(())
}

impl fmt::Display for Table {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Table::Checks {
                header,
                opts,
                checks,
            } => {
                let mode = if opts.fast {
                    format!(
                        "fast mode ({} random projections vᵀJu per input)",
                        opts.projections
                    )
                } else {
                    "full mode (every Jacobian entry)".to_string()
                };
                writeln!(f, "{header}")?;
                writeln!(f, "float64, {mode}; eps {:e}, {}", opts.eps, opts.tolerance)?;
                writeln!(
                    f,
                    "(max rel err: |analytic − numeric| / max(‖g‖, |numeric|), ‖g‖ the norm of the gradient each comparison projects)"
                )?;
                let mut rows = vec![[
                    "check",
                    "input",
                    "checked",
                    "max abs err",
                    "max rel err",
                    "result",
                ]
                .map(String::from)
                .to_vec()];
                let mut kinks = Vec::new();
                let mut failures = Vec::new();
                for c in checks {
                    if c.report.inputs.is_empty() {
                        rows.push(vec![
                            c.function.clone(),
                            "(reads no output: constant)".into(),
                            "0".into(),
                            "-".into(),
                            "-".into(),
                            "pass".into(),
                        ]);
                    }
                    for i in &c.report.inputs {
                        let unit = match c.report.mode {
                            CheckMode::Full => "elem",
                            CheckMode::Fast => "proj",
                        };
                        let result = match &i.verdict {
                            Verdict::Pass => "pass",
                            Verdict::Kink(_) => {
                                kinks.push((c.function.clone(), i));
                                "kink"
                            }
                            Verdict::Fail(_) => {
                                failures.push((c.function.clone(), i));
                                "FAIL"
                            }
                        };
                        rows.push(vec![
                            c.function.clone(),
                            i.name.clone(),
                            format!("{} {unit}", i.checked),
                            sci(i.max_abs_error),
                            sci(i.max_rel_error),
                            result.into(),
                        ]);
                    }
                }
                write_rows(f, &rows, 2)?;
                let inputs: usize = checks.iter().map(|c| c.report.inputs.len()).sum();
                if !kinks.is_empty() {
                    writeln!(
                        f,
                        "{} kinks (a leaky ReLU, max, L1 or the warp's bilinear weights within the step; passed on this evidence):",
                        kinks.len()
                    )?;
                    for (function, i) in &kinks {
                        writeln!(f, "  {function} → {}: {}", i.name, i.verdict)?;
                    }
                }
                if failures.is_empty() {
                    writeln!(
                        f,
                        "passed: {} checks of {inputs} inputs ({} kinks)",
                        checks.len(),
                        kinks.len()
                    )?;
                } else {
                    writeln!(f, "FAILED: {} of {inputs} inputs", failures.len())?;
                    for (function, i) in failures {
                        let worst = match &i.worst {
                            Some((at, c)) => {
                                let at = match at {
                                    Location::Element { .. } => format!("element {at}"),
                                    Location::Projection(_) => at.to_string(),
                                };
                                format!(
                                    "worst at {at}: analytic {:.10e}, numeric {:.10e}",
                                    c.analytic, c.numeric
                                )
                            }
                            None => "nothing compared".into(),
                        };
                        writeln!(f, "  {function} → {}: {}; {worst}", i.name, i.verdict)?;
                    }
                }
                Ok(())
            }
            Table::Distances { header, rows } => {
                writeln!(f, "{header}")?;
                writeln!(
                    f,
                    "float32 analytic gradients against float64 (the same checks; reported, not judged)"
                )?;
                let mut cells = vec![[
                    "check",
                    "input",
                    "elements",
                    "max |g32 − g64|",
                    "‖g32 − g64‖/‖g64‖",
                ]
                .map(String::from)
                .to_vec()];
                for r in rows {
                    cells.push(vec![
                        r.function.clone(),
                        r.input.clone(),
                        r.elements.to_string(),
                        sci(r.max_abs),
                        sci(r.rel),
                    ]);
                }
                write_rows(f, &cells, 2)?;
                let worst = rows.iter().map(|r| r.rel).fold(0.0, f64::max);
                writeln!(f, "largest relative distance: {}", sci(worst))
            }
        }
    }
}

//! A whole golden folder through the runners, in float64 and float32:
//! what `tests/golden.rs` asserts on, and what the runner's own tests
//! feed damaged folders to.

use std::collections::BTreeSet;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use tensor::DType;

use super::{case_files, load_case, run_case, Outcome};

/// Every op of the golden README: each must have a file.
pub const GOLDEN_OPS: [&str; 21] = [
    "conv2d",
    "conv3d",
    "conv_transpose3d",
    "batch_norm",
    "leaky_relu",
    "max_pool2d",
    "avg_pool2d",
    "avg_pool2d_ceil",
    "bilinear",
    "trilinear",
    "warp",
    "cost_volume",
    "soft_argmin",
    "ssim_dist",
    "softmax",
    "log_softmax",
    "cross_entropy",
    "adam",
    "total_loss",
    "model_weights",
    "model_io",
];

/// What a folder gave: one line per comparison, and the failures (a
/// comparison out of tolerance, a case that could not run, an argument no
/// runner reads, an op of the README without a file, a file no runner
/// knows).
#[derive(Default)]
pub struct FolderReport {
    pub lines: Vec<String>,
    pub failures: Vec<String>,
    /// Case × element type runs made.
    pub ran: usize,
}

fn panic_text(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<String>()
        .cloned()
        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "a panic".into())
}

pub fn run_folder(dir: &Path) -> FolderReport {
    let mut r = FolderReport::default();
    let mut ops = BTreeSet::new();
    for path in case_files(dir) {
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        let case = load_case(&path);
        ops.insert(case.op.clone());
        let mut data = false;
        for dtype in [DType::F64, DType::F32] {
            let outcome = match catch_unwind(AssertUnwindSafe(|| run_case(&case, dtype))) {
                Ok(o) => o,
                Err(e) => {
                    r.failures.push(format!(
                        "{file} [{dtype}]: the case could not run: {}",
                        panic_text(&*e)
                    ));
                    continue;
                }
            };
            match outcome {
                Outcome::Ran(checks) => {
                    r.ran += 1;
                    for c in checks {
                        let status = if c.passed() { "ok  " } else { "FAIL" };
                        r.lines.push(format!(
                            "{status} {file} [{dtype}] {}: rel err {:.2e} (tol {:.2e})",
                            c.name, c.err, c.tol
                        ));
                        if !c.passed() {
                            r.failures.push(format!(
                                "{file} [{dtype}] {}: {:.3e} > {:.2e}",
                                c.name, c.err, c.tol
                            ));
                        }
                    }
                }
                // Read by the case that uses it (the model's weights).
                Outcome::Data => data = true,
                Outcome::Unknown if dtype == DType::F64 => r
                    .failures
                    .push(format!("{file}: op '{}', which no runner knows", case.op)),
                Outcome::Unknown => {}
            }
        }
        for arg in case.unread_args().into_iter().filter(|_| !data) {
            r.failures.push(format!(
                "{file}: argument '{arg}' is not read by the '{}' runner (not honoured)",
                case.op
            ));
        }
    }
    for op in GOLDEN_OPS.iter().filter(|op| !ops.contains(**op)) {
        r.failures.push(format!(
            "{}: no golden file of op '{op}' (the golden README lists it)",
            dir.display()
        ));
    }
    r
}

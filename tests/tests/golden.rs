//! Every golden file in the golden folder, in float64 and float32.
//! Prints each case's errors. Every op of the golden folder has a runner
//! now, so a file whose op no runner knows is a failure.

use integration_tests::golden::{case_files, golden_dir, load_case, run_case, Outcome};
use tensor::DType;

#[test]
fn golden_cases() {
    let mut failures = Vec::new();
    let mut skipped = Vec::new();
    let mut ran = 0;
    println!("golden folder: {}", golden_dir().display());
    for path in case_files() {
        let case = load_case(&path);
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        for dtype in [DType::F64, DType::F32] {
            match run_case(&case, dtype) {
                Outcome::Ran(checks) => {
                    ran += 1;
                    for c in checks {
                        let status = if c.passed() { "ok  " } else { "FAIL" };
                        println!(
                            "{status} {file} [{dtype}] {}: rel err {:.2e} (tol {:.0e})",
                            c.name, c.err, c.tol
                        );
                        if !c.passed() {
                            failures.push(format!(
                                "{file} [{dtype}] {}: {:.3e} > {:.0e}",
                                c.name, c.err, c.tol
                            ));
                        }
                    }
                }
                Outcome::Data => {}
                Outcome::Unknown => {
                    if dtype == DType::F64 {
                        skipped.push(format!("{file} (op '{}')", case.op));
                    }
                }
            }
        }
    }
    println!("ran {ran} case×dtype runs");
    assert!(ran > 0, "no golden case ran");
    assert!(
        skipped.is_empty(),
        "golden files of an op no runner knows:\n{}",
        skipped.join("\n")
    );
    assert!(
        failures.is_empty(),
        "golden mismatches:\n{}",
        failures.join("\n")
    );
}

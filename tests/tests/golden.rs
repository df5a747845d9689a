//! Every golden file in the golden folder, in float64 and float32.
//! Prints each case's errors. A comparison out of tolerance, a file whose
//! op no runner knows, an op of the golden README with no file, and an
//! argument a runner does not read are failures.

use integration_tests::golden::{golden_dir, run_folder};

#[test]
fn golden_cases() {
    let dir = golden_dir();
    println!("golden folder: {}", dir.display());
    let report = run_folder(&dir);
    for line in &report.lines {
        println!("{line}");
    }
    println!("ran {} case×dtype runs", report.ran);
    assert!(
        report.failures.is_empty(),
        "golden failures:\n{}",
        report.failures.join("\n")
    );
}

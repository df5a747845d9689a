//! Numeric faults: a learning rate of 1e30 makes the second step's loss
//! NaN. `train` stops before the optimiser step, naming the loss term and
//! the step, and writes no checkpoint of it; with `--skip-nonfinite` it
//! skips such batches, finishes, and every checkpoint it writes is finite.

mod support;

use std::path::Path;

use support::{checkpoint_tensors, run, small_train, stderr, temp_dir};

/// Three steps at a rate that makes step 2's loss NaN, checkpointed every
/// step.
fn args(out: &Path, data: &Path, more: &[&str]) -> Vec<String> {
    let mut flags = vec!["--lr", "1e30"];
    flags.extend(more);
    small_train(out, data, "3", ["1", "100"], &flags)
}

#[test]
fn a_nan_loss_stops_the_step_or_skips_the_batch() {
    let dir = temp_dir("numeric");
    let data = dir.join("data");
    let (stop, skip) = (dir.join("stop"), dir.join("skip"));

    let o = run("train", &args(&stop, &data, &[]));
    let err = stderr(&o);
    assert!(!o.status.success(), "a NaN loss must stop the run: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("step 2:")
            && err.contains("loss term '")
            && err.contains("stopped before the optimiser step"),
        "the message names the step and the term: {err}"
    );
    let ckpts = stop.join("checkpoints");
    assert!(
        ckpts.join("step-0000001.safetensors").exists(),
        "step 1 was checkpointed"
    );
    assert!(
        !ckpts.join("step-0000002.safetensors").exists(),
        "no checkpoint of the failed step"
    );

    let o = run("train", &args(&skip, &data, &["--skip-nonfinite"]));
    let err = stderr(&o);
    assert!(
        o.status.success(),
        "--skip-nonfinite finishes the run: {err}"
    );
    for entry in std::fs::read_dir(skip.join("checkpoints")).unwrap() {
        let path = entry.unwrap().path();
        for (name, values) in checkpoint_tensors(&path) {
            assert!(
                values.iter().all(|v| v.is_finite()),
                "{}: {name} holds a non-finite value",
                path.display()
            );
        }
    }
}

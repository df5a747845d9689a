//! Numeric faults: a learning rate of 1e30 makes the second step's loss
//! NaN. `train` stops before the optimiser step, naming the loss term and
//! the step, and writes no checkpoint of it; with `--skip-nonfinite` it
//! skips such batches, finishes, and every checkpoint it writes is finite.

mod support;

use support::{checkpoint_tensors, run, stderr, temp_dir};

fn args<'a>(out: &'a str, data: &'a str, more: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "--out",
        out,
        "--synth-dir",
        data,
        "--synth-count",
        "5",
        "--synth-size",
        "64x128",
        "--crop",
        "64x128",
        "--steps",
        "3",
        "--checkpoint-every",
        "1",
        "--validate-every",
        "100",
        "--val-pairs",
        "1",
        "--lr",
        "1e30",
        "--quiet",
    ];
    v.extend(more);
    v
}

#[test]
fn a_nan_loss_stops_the_step_or_skips_the_batch() {
    let dir = temp_dir("numeric");
    let data = dir.join("data");
    let (stop, skip) = (dir.join("stop"), dir.join("skip"));
    let (data, stop_s, skip_s) = (
        data.to_str().unwrap(),
        stop.to_str().unwrap(),
        skip.to_str().unwrap(),
    );

    let o = run("train", &args(stop_s, data, &[]));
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

    let o = run("train", &args(skip_s, data, &["--skip-nonfinite"]));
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

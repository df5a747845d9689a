//! `train --replicas N`: data-parallel training on CPU threads as a user
//! runs it. A run of 2 replicas resumed from its checkpoint ends with the
//! weights of the uninterrupted one; its checkpoint resumes on 1 or 3
//! replicas; bad parallel flags are one-line errors.

mod support;

use std::path::Path;
use std::process::Output;

use support::{
    assert_resumed_equals_straight, checkpoint_tensors as tensors, small_train, stderr, temp_dir,
};

fn train(args: &[String]) -> Output {
    support::run("train", args)
}

/// A very small run, checkpointed every 2 steps, validated at the end.
fn args(out: &Path, data: &Path, steps: &str, more: &[&str]) -> Vec<String> {
    small_train(out, data, steps, ["2", "100"], more)
}

fn steps_logged(out: &Path) -> usize {
    std::fs::read_to_string(out.join("log.jsonl"))
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"loss\""))
        .count()
}

#[test]
fn two_replicas_resume_exactly_and_on_any_count() {
    let dir = temp_dir("resume");
    let data = dir.join("data");
    let (straight, resumed) = (dir.join("straight"), dir.join("resumed"));
    let two = ["--replicas", "2", "--sync-bn"];

    let o = train(&args(&straight, &data, "4", &two));
    assert!(o.status.success(), "train failed: {}", stderr(&o));
    assert_eq!(steps_logged(&straight), 4);

    let o = train(&args(&resumed, &data, "2", &two));
    assert!(o.status.success(), "{}", stderr(&o));
    let mid = resumed.join("checkpoints/step-0000002.safetensors");
    let mut more = two.to_vec();
    more.extend(["--resume", mid.to_str().unwrap()]);
    let o = train(&args(&resumed, &data, "4", &more));
    assert!(o.status.success(), "resume failed: {}", stderr(&o));
    let last = "checkpoints/step-0000004.safetensors";
    let a = assert_resumed_equals_straight(&straight.join(last), &resumed.join(last));
    // The weights moved.
    let first = tensors(&mid);
    assert!(first.iter().zip(&a).any(|((_, x), (_, y))| x != y));

    // The checkpoint of 2 replicas goes on with 1 or 3.
    for n in ["1", "3"] {
        let out = dir.join(format!("on-{n}"));
        let o = train(&args(
            &out,
            &data,
            "3",
            &["--replicas", n, "--resume", mid.to_str().unwrap()],
        ));
        assert!(
            o.status.success(),
            "resume on {n} replicas failed: {}",
            stderr(&o)
        );
        assert!(out.join("checkpoints/step-0000003.safetensors").is_file());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_parallel_flags_are_one_line_errors() {
    let dir = temp_dir("bad");
    let data = dir.join("data");
    for (flags, needle) in [
        (&["--replicas", "0"][..], "--replicas 0"),
        (&["--devices", "0,1"][..], "--devices 0,1"),
    ] {
        let o = train(&args(&dir.join("out"), &data, "1", flags));
        let err = stderr(&o);
        assert!(!o.status.success(), "{flags:?} succeeded");
        assert!(!err.contains("panicked"), "{flags:?}: {err}");
        assert!(err.contains(needle), "{flags:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{flags:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

//! Resumes as a user makes them: a small run on the README's relative
//! paths, resumed from another working folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dispsegnet::train::log::Record;

use super::{checkpoint_tensors, exe, stderr};

/// The flags of a very small run of 4 steps (a checkpoint and a
/// validation every 2) on the README's relative defaults: `--out
/// runs/train` and `--synth-dir runs/data`, under the working folder.
pub fn small_relative(more: &[&str]) -> Vec<String> {
    let mut v = vec![
        "--synth-count",
        "5",
        "--synth-size",
        "64x128",
        "--crop",
        "64x128",
        "--steps",
        "4",
        "--checkpoint-every",
        "2",
        "--validate-every",
        "2",
        "--val-pairs",
        "1",
        "--quiet",
    ];
    v.extend(more);
    v.into_iter().map(String::from).collect()
}

/// `train` with `args` in the working folder `cwd` (made if need be).
pub fn train_in(cwd: &Path, args: &[String]) -> Output {
    std::fs::create_dir_all(cwd).unwrap();
    Command::new(exe("train"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

/// A 4-step run in `<dir>/work` with the README's relative paths and
/// `flags`, then, from the empty working folder `<dir>/elsewhere`, resumes
/// of its step-2 checkpoint, each with the flags of one of `resumes`
/// beside `--resume`: each must warn of nothing, write nothing into the
/// working folder, and end with the uninterrupted run's log and tensors.
/// Returns the run folder.
pub fn resumes_are_exact(dir: &Path, flags: &[&str], resumes: &[&[&str]]) -> PathBuf {
    let work = dir.join("work");
    let o = train_in(&work, &small_relative(flags));
    assert!(o.status.success(), "{}", stderr(&o));
    let out = work.join("runs/train");
    let last = out.join("checkpoints/step-0000004.safetensors");
    let straight = checkpoint_tensors(&last);
    let losses = step_losses(&out);
    for more in resumes {
        let elsewhere = dir.join("elsewhere");
        let _ = std::fs::remove_dir_all(&elsewhere);
        let mut args: Vec<String> = [
            "--resume",
            "../work/runs/train/checkpoints/step-0000002.safetensors",
            "--quiet",
        ]
        .map(String::from)
        .to_vec();
        args.extend(more.iter().map(|s| s.to_string()));
        // The resume must write the step-4 checkpoint itself: one left
        // from the uninterrupted run would make the comparison vacuous.
        std::fs::remove_file(&last).unwrap();
        let o = train_in(&elsewhere, &args);
        assert!(o.status.success(), "resume {more:?}: {}", stderr(&o));
        assert!(
            !stderr(&o).contains("warning"),
            "resume {more:?}: {}",
            stderr(&o)
        );
        let written: Vec<_> = std::fs::read_dir(&elsewhere)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert!(
            written.is_empty(),
            "resume {more:?} wrote into the working folder: {written:?}"
        );
        assert_resumed_equals_straight_tensors(&straight, &last);
        assert_eq!(
            step_losses(&out),
            losses,
            "resume {more:?}: the log differs from the uninterrupted run's"
        );
    }
    out
}

/// The names of the terms of each step's record in a run's log.
pub fn step_terms(out: &Path) -> Vec<(u64, Vec<String>)> {
    std::fs::read_to_string(out.join("log.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| match serde_json::from_str::<Record>(l).ok()? {
            Record::Step(s) => Some((s.step, s.terms.keys().cloned().collect())),
            _ => None,
        })
        .collect()
}

/// The checkpoint at `path` holds `want`'s tensors, bit for bit.
#[track_caller]
pub fn assert_resumed_equals_straight_tensors(want: &[(String, Vec<f64>)], path: &Path) {
    let got = checkpoint_tensors(path);
    assert_eq!(got.len(), want.len());
    for ((na, va), (nb, vb)) in want.iter().zip(&got) {
        assert_eq!(na, nb);
        assert!(va == vb, "{na} differs from the uninterrupted run's");
    }
}

/// Each step of a run's log with its loss.
pub fn step_losses(out: &Path) -> Vec<(u64, f64)> {
    std::fs::read_to_string(out.join("log.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| match serde_json::from_str::<Record>(l).ok()? {
            Record::Step(s) => Some((s.step, s.loss)),
            _ => None,
        })
        .collect()
}

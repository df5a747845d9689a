//! Resuming a run as a user does: `--resume CHECKPOINT` alone, from any
//! working folder; with a flag that replaces the checkpoint's value; and
//! from the run's final checkpoint (only the final validation and summary
//! are left).

mod support;

use std::path::Path;
use std::process::Command;

use dispsegnet::train::log::Record;
use support::{checkpoint_tensors, exe, run, small_train, stderr, temp_dir};

#[test]
fn a_run_resumed_from_its_final_checkpoint_reports_no_speed_of_zero() {
    let dir = temp_dir("resume-final");
    let (out, data) = (dir.join("run"), dir.join("data"));
    let args = small_train(&out, &data, "2", ["2", "2"], &[]);
    let o = run("train", &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let last = out.join("checkpoints/step-0000002.safetensors");
    let mut again = args.clone();
    again.extend(["--resume".to_string(), last.to_str().unwrap().to_string()]);
    let o = run("train", &again);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(!stdout.contains("0.00 steps/s"), "{stdout}");
    assert!(
        stdout.contains("resumed at its last step, 2 in"),
        "{stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_ne!(summary["steps_per_second"].as_f64(), Some(0.0), "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_alone_continues_the_run_in_its_folder_with_its_settings() {
    let dir = temp_dir("resume-alone");
    let (out, data) = (dir.join("run"), dir.join("data"));
    // Flags unlike the defaults, so that a resume that took the defaults
    // would differ: another crop, rate, seed, loss terms and data size.
    let more = ["--lr", "0.002", "--seed", "3", "--no-smoothness"];
    let o = run("train", &small_train(&out, &data, "4", ["2", "2"], &more));
    assert!(o.status.success(), "{}", stderr(&o));
    let last = out.join("checkpoints/step-0000004.safetensors");
    let straight = checkpoint_tensors(&last);
    let losses = step_losses(&out);

    // From another working folder, with no flag but --resume (and --quiet).
    let cwd = dir.join("elsewhere");
    std::fs::create_dir_all(&cwd).unwrap();
    let mid = out.join("checkpoints/step-0000002.safetensors");
    let o = Command::new(exe("train"))
        .args(["--resume", mid.to_str().unwrap(), "--quiet"])
        .current_dir(&cwd)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_dir(&cwd).unwrap().count(),
        0,
        "the resume wrote into the working folder"
    );
    assert_resumed_equals_straight_tensors(&straight, &last);
    assert_eq!(
        step_losses(&out),
        losses,
        "the resumed log differs from the uninterrupted run's"
    );

    // A flag given replaces the checkpoint's value: two more steps; one
    // that shapes learning is warned of.
    let o = run(
        "train",
        &[
            "--resume",
            last.to_str().unwrap(),
            "--steps",
            "6",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        stdout.contains("trained steps 5-6 (resumed at step 4) in"),
        "{stdout}"
    );
    assert!(out.join("checkpoints/step-0000006.safetensors").is_file());
    let six = out.join("checkpoints/step-0000006.safetensors");
    let o = run(
        "train",
        &[
            "--resume",
            six.to_str().unwrap(),
            "--steps",
            "7",
            "--lr",
            "0.5",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("lr: 0.5 here, 0.002 in the checkpoint"),
        "{}",
        stderr(&o)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The checkpoint at `path` holds `want`'s tensors, bit for bit.
#[track_caller]
fn assert_resumed_equals_straight_tensors(want: &[(String, Vec<f64>)], path: &Path) {
    let got = checkpoint_tensors(path);
    assert_eq!(got.len(), want.len());
    for ((na, va), (nb, vb)) in want.iter().zip(&got) {
        assert_eq!(na, nb);
        assert!(va == vb, "{na} differs from the uninterrupted run's");
    }
}

/// Each step of a run's log with its loss.
fn step_losses(out: &Path) -> Vec<(u64, f64)> {
    std::fs::read_to_string(out.join("log.jsonl"))
        .unwrap()
        .lines()
        .filter_map(|l| match serde_json::from_str::<Record>(l).ok()? {
            Record::Step(s) => Some((s.step, s.loss)),
            _ => None,
        })
        .collect()
}

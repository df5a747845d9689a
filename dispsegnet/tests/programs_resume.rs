//! Resuming a run as a user does: `--resume CHECKPOINT` alone, from any
//! working folder; with a flag that replaces the checkpoint's value; and
//! from the run's final checkpoint (only the final validation and summary
//! are left).

mod support;

use support::resume::{resumes_are_exact, small_relative, step_terms, train_in};
use support::{run, small_train, stderr, temp_dir};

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
    // Flags unlike the defaults, so that a resume that took the defaults
    // would differ: another rate, seed and loss terms; resumed from
    // another working folder with no flag but --resume (and --quiet).
    let more = ["--lr", "0.002", "--seed", "3", "--no-smoothness"];
    let out = resumes_are_exact(&dir, &more, &[&[]]);
    let last = out.join("checkpoints/step-0000004.safetensors");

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

#[test]
fn a_run_with_the_occlusion_mask_resumes_exactly_from_its_checkpoint_alone() {
    let dir = temp_dir("resume-occlusion");
    let out = resumes_are_exact(&dir, &["--occlusion-mask"], &[&[], &["--occlusion-mask"]]);
    for (step, terms) in step_terms(&out) {
        for name in [
            "init.occluded_photometric.left",
            "ref.occluded_photometric.right",
        ] {
            assert!(
                terms.iter().any(|t| t == name),
                "step {step} has no {name}: {terms:?}"
            );
        }
        assert!(
            !terms.iter().any(|t| t == "init.photometric.left"),
            "step {step} trains the plain photometric term: {terms:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_whose_refinement_sees_the_image_resumes_exactly_and_loads_as_that_network() {
    let dir = temp_dir("resume-refine-image");
    let out = resumes_are_exact(&dir, &["--refine-image"], &[&[], &["--refine-image"]]);
    let last = out.join("checkpoints/step-0000004.safetensors");
    // The tiny refinement's input: D_init, the 8 embedding channels and
    // the image's 3.
    let ckpt = layers::checkpoint::Checkpoint::read(&last).unwrap();
    let w = ckpt.tensor("refine.inp.conv.weight").unwrap();
    assert_eq!(w.shape(), [8, 12, 3, 3]);
    let model = dispsegnet::weights::load_model(&last, None).unwrap();
    assert!(
        model.config().refine_image,
        "infer and eval would build another network"
    );

    // A start of the SPEC's network does not fit it, and the refusal says
    // which tensor and which flag.
    let plain = dir.join("plain");
    let o = train_in(&plain, &small_relative(&[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let start = plain.join("runs/train/checkpoints/step-0000004.safetensors");
    let o = train_in(
        &dir.join("init"),
        &small_relative(&["--refine-image", "--init", start.to_str().unwrap()]),
    );
    assert!(!o.status.success(), "a start of another network was taken");
    for part in ["--init", "refine.inp.conv.weight"] {
        assert!(
            stderr(&o).contains(part),
            "{part} not named: {}",
            stderr(&o)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_resume_restating_the_runs_seed_flags_is_exact() {
    let dir = temp_dir("resume-seeds");
    resumes_are_exact(
        &dir.join("data-seed"),
        &["--seed", "1", "--data-seed", "3"],
        &[&[], &["--seed", "1", "--data-seed", "3"]],
    );
    resumes_are_exact(
        &dir.join("init-seed"),
        &["--seed", "1", "--init-seed", "2"],
        &[
            &[],
            &["--seed", "1", "--init-seed", "2"],
            &["--init-seed", "2"],
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_resume_never_writes_into_another_runs_folder() {
    let dir = temp_dir("resume-other-run");
    let work = dir.join("work");
    let o = train_in(&work, &small_relative(&[]));
    assert!(o.status.success(), "{}", stderr(&o));
    // The checkpoint copied away; another run then lives in the folder.
    let copy = dir.join("copy.safetensors");
    std::fs::copy(
        work.join("runs/train/checkpoints/step-0000002.safetensors"),
        &copy,
    )
    .unwrap();
    std::fs::remove_dir_all(work.join("runs/train")).unwrap();
    let o = train_in(&work, &small_relative(&["--seed", "5"]));
    assert!(o.status.success(), "{}", stderr(&o));
    let before = support::snapshot(&work.join("runs/train"));
    let o = train_in(
        &work,
        &["--resume".to_string(), copy.to_str().unwrap().into()],
    );
    support::assert_refused(
        "a resume into another run's folder",
        &o,
        &["runs/train", "another run", "--out"],
    );
    support::assert_unchanged("the other run", &work.join("runs/train"), &before);
    let _ = std::fs::remove_dir_all(&dir);
}

//! The programs as a user runs them: a short training run and its resume,
//! eval and infer on its checkpoint, and bad input of every kind, each a
//! one-line error naming what is wrong, a non-zero exit, no panic.

mod support;

use std::path::Path;
use std::process::Output;

use layers::checkpoint::Checkpoint;
use support::{assert_resumed_equals_straight, run, small_train, stderr, temp_dir};

/// A failed run: non-zero exit, no panic, a message containing `needle`.
#[track_caller]
fn assert_fails_with(o: &Output, needle: &str) {
    let err = stderr(o);
    assert!(
        !o.status.success(),
        "expected failure, got success; stderr: {err}"
    );
    assert!(
        !err.contains("panicked"),
        "panic instead of an error: {err}"
    );
    assert!(
        err.contains(needle),
        "message does not mention '{needle}': {err}"
    );
}

/// A very small run, checkpointed and validated every 2 steps.
fn train_args(out: &Path, data: &Path, steps: &str, more: &[&str]) -> Vec<String> {
    small_train(out, data, steps, ["2", "2"], more)
}

#[test]
fn train_resume_eval_infer() {
    let dir = temp_dir("train");
    let data = dir.join("data");
    let (straight, resumed) = (dir.join("straight"), dir.join("resumed"));

    let o = run("train", &train_args(&straight, &data, "4", &[]));
    assert!(o.status.success(), "train failed: {}", stderr(&o));
    for f in ["log.jsonl", "curves.png", "summary.json", "validation.json"] {
        assert!(straight.join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(straight.join("summary.json")).unwrap())
            .unwrap();
    // The generated pairs have ground truth and labels: every figure is a
    // number (a `null` would be a figure that was not measured).
    for key in [
        "steps",
        "seconds",
        "steps_per_second",
        "d1_all",
        "d1_noc",
        "epe",
        "miou",
    ] {
        assert!(
            summary.get(key).is_some_and(|v| v.is_number()),
            "summary.json: {key} is {:?}, not a number",
            summary.get(key)
        );
    }
    let speed = summary["steps_per_second"].as_f64().unwrap();
    assert!(speed > 0.0, "summary.json: steps_per_second {speed}");
    assert!(std::fs::read_dir(straight.join("samples")).unwrap().count() > 0);

    // Two steps, then resume from that checkpoint for the other two.
    let o = run("train", &train_args(&resumed, &data, "2", &[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let mid = resumed.join("checkpoints/step-0000002.safetensors");
    let args = train_args(&resumed, &data, "4", &["--resume", mid.to_str().unwrap()]);
    let o = run("train", &args);
    assert!(o.status.success(), "resume failed: {}", stderr(&o));
    assert!(
        !stderr(&o).contains("other settings"),
        "a resume with the same flags warns: {}",
        stderr(&o)
    );
    let last = "checkpoints/step-0000004.safetensors";
    assert_resumed_equals_straight(&straight.join(last), &resumed.join(last));

    // A resume with another learning rate runs, and says so.
    let from = resumed.join(last);
    let args = train_args(
        &resumed,
        &data,
        "5",
        &["--lr", "0.5", "--resume", from.to_str().unwrap()],
    );
    let o = run("train", &args);
    assert!(
        o.status.success(),
        "resume with --lr failed: {}",
        stderr(&o)
    );
    assert!(
        stderr(&o).contains("other settings than the checkpoint's run: lr: 0.5 here"),
        "no warning of the changed rate: {}",
        stderr(&o)
    );

    // eval and infer on the checkpoint and the generated KITTI-layout folder.
    let ckpt = straight.join(last);
    let kitti = support::generated_kitti(&data);
    let eval_json = dir.join("eval.json");
    let o = run(
        "eval",
        &[
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--data",
            kitti.to_str().unwrap(),
            "--out",
            eval_json.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "eval failed: {}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("D1-all") && table.contains("post-processed"),
        "{table}"
    );
    assert!(eval_json.is_file());

    let infer_out = dir.join("infer");
    let left = kitti.join("image_2/000000_10.png");
    let right = kitti.join("image_3/000000_10.png");
    let gt = kitti.join("disp_occ_0/000000_10.png");
    let raw = dir.join("raw.safetensors");
    let o = run(
        "infer",
        &[
            "--left",
            left.to_str().unwrap(),
            "--right",
            right.to_str().unwrap(),
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--out",
            infer_out.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
            "--raw",
            raw.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "infer failed: {}", stderr(&o));
    for f in [
        "disparity.png",
        "disparity_color.png",
        "segmentation.png",
        "error.png",
        "points.ply",
    ] {
        assert!(infer_out.join(f).is_file(), "{f} missing");
    }
    assert!(Checkpoint::read(&raw)
        .unwrap()
        .names()
        .any(|n| n == "disp.left"));

    // A checkpoint of another preset is refused, naming it.
    let o = run(
        "eval",
        &[
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--data",
            kitti.to_str().unwrap(),
            "--preset",
            "paper",
        ],
    );
    assert_fails_with(&o, "preset");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_gives_one_line_errors() {
    let dir = temp_dir("bad");
    let missing = dir.join("nope.png");
    let not_png = dir.join("not.png");
    std::fs::write(&not_png, b"hello, not an image").unwrap();
    let not_ckpt = dir.join("ckpt.safetensors");
    std::fs::write(&not_ckpt, b"\x10\x00\x00\x00\x00\x00\x00\x00{garbage").unwrap();
    let (m, n, c) = (
        missing.to_str().unwrap(),
        not_png.to_str().unwrap(),
        not_ckpt.to_str().unwrap(),
    );

    assert_fails_with(
        &run("infer", &["--left", m, "--right", m, "--checkpoint", c]),
        "nope.png",
    );
    assert_fails_with(
        &run("infer", &["--left", n, "--right", n, "--checkpoint", c]),
        "not a PNG",
    );
    let small = dir.join("small.png");
    let big = dir.join("big.png");
    image::RgbImage::new(16, 8).save(&small).unwrap();
    image::RgbImage::new(32, 8).save(&big).unwrap();
    let o = run(
        "infer",
        &[
            "--left",
            small.to_str().unwrap(),
            "--right",
            big.to_str().unwrap(),
            "--checkpoint",
            c,
        ],
    );
    assert_fails_with(&o, "differs");
    let o = run(
        "infer",
        &[
            "--left",
            small.to_str().unwrap(),
            "--right",
            small.to_str().unwrap(),
            "--checkpoint",
            c,
        ],
    );
    assert_fails_with(&o, "ckpt.safetensors");
    assert_fails_with(&run("train", &["--preset", "huge"]), "huge");
    assert_fails_with(&run("train", &["--data", "imagenet:/x"]), "imagenet");
    assert_fails_with(&run("train", &["--crop", "12by3"]), "12by3");
    assert_fails_with(&run("train", &["--device", "tpu"]), "tpu");
    assert_fails_with(
        &run("train", &["--data", &format!("kitti:{m}")]),
        "nope.png",
    );
    // An output path that is a file of the user's is left alone.
    let user_file = dir.join("precious.txt");
    std::fs::write(&user_file, b"keep me").unwrap();
    let o = run(
        "infer",
        &[
            "--left",
            small.to_str().unwrap(),
            "--right",
            small.to_str().unwrap(),
            "--checkpoint",
            c,
            "--out",
            user_file.to_str().unwrap(),
        ],
    );
    assert_fails_with(&o, "precious.txt");
    assert_eq!(std::fs::read(&user_file).unwrap(), b"keep me");
    let _ = std::fs::remove_dir_all(&dir);
}

//! `adapt`, end to end with tiny steps on a folder of three generated
//! pairs: the synthetic start made, the adaptation trained from it, every
//! pair's maps raw and post-processed with their figures; a second call
//! reuses both stages and writes the same maps; a start is shared between
//! output folders; a folder of another run, a bad folder of pairs and a
//! bad start are refused before anything is trained.

mod support;

use std::path::{Path, PathBuf};
use std::process::Output;

use support::{assert_refused, run, stderr, temp_dir, tiny_kitti};

/// A folder `left/`, `right/`, `disp/` of `n` generated 64×128 pairs.
fn pairs_folder(root: &Path, n: usize) -> PathBuf {
    let kitti = tiny_kitti(&root.join("generated"), n, 64, 128);
    let pairs = root.join("pairs");
    for (from, to) in [
        ("image_2", "left"),
        ("image_3", "right"),
        ("disp_occ_0", "disp"),
    ] {
        std::fs::create_dir_all(pairs.join(to)).unwrap();
        for e in std::fs::read_dir(kitti.join(from)).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, pairs.join(to).join(p.file_name().unwrap())).unwrap();
        }
    }
    pairs
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `adapt` on `pairs` into `out`, its starts under `starts`, with 2
/// steps of the start and `steps` of the adaptation on 64×128 crops and 5
/// generated scenes.
fn adapt(pairs: &Path, starts: &Path, out: &Path, steps: &str, more: &[&str]) -> Output {
    let data = format!("pairs:{}", s(pairs));
    let mut args = vec![
        "--data",
        &data,
        "--starts",
        s(starts),
        "--start-scenes",
        "5",
        "--start-steps",
        "2",
        "--steps",
        steps,
        "--crop",
        "64x128",
        "--out",
        s(out),
        "--quiet",
    ];
    args.extend(more);
    run("adapt", &args)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

#[test]
fn adapt_makes_a_start_adapts_and_writes_every_pairs_maps() {
    let dir = temp_dir("adapt");
    let pairs = pairs_folder(&dir, 3);
    let starts = dir.join("starts");
    let out = dir.join("out");
    let o = adapt(&pairs, &starts, &out, "2", &[]);
    assert!(o.status.success(), "adapt failed: {}", stderr(&o));
    let start = starts.join("tiny-seed0-5scenes-2steps/checkpoints/step-0000002.safetensors");
    assert!(
        start.is_file(),
        "no start at {}: {}",
        start.display(),
        stdout(&o)
    );
    let adapted = out.join("train/checkpoints/step-0000002.safetensors");
    assert!(adapted.is_file(), "{}", stdout(&o));

    let names = ["000000_10", "000001_10", "000002_10"];
    for name in names {
        for kind in ["raw", "postprocessed"] {
            for f in [
                "disparity.png",
                "disparity.pfm",
                "segmentation.png",
                "error.png",
                "points.ply",
            ] {
                let p = out.join(kind).join(name).join(f);
                assert!(p.is_file(), "missing {}", p.display());
            }
        }
    }
    // The figures of each pair, raw and post-processed, as `eval
    // --predicted` scores the written maps.
    let scores: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scores.json")).unwrap()).unwrap();
    let scores = scores.as_array().unwrap();
    assert_eq!(scores.len(), 3);
    for (row, name) in scores.iter().zip(names) {
        assert_eq!(row["pair"], name);
        for kind in ["raw", "postprocessed"] {
            let bad2 = row[kind]["bad2"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&bad2), "{row}");
        }
    }
    let o_eval = run(
        "eval",
        &[
            "--predicted",
            s(&out.join("raw")),
            "--data",
            &format!("pairs:{}", s(&pairs)),
            "--split",
            "all",
            "--out",
            s(&dir.join("eval.json")),
        ],
    );
    assert!(o_eval.status.success(), "eval failed: {}", stderr(&o_eval));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    let pixels: u64 = scores
        .iter()
        .map(|r| r["raw"]["pixels"].as_u64().unwrap())
        .sum();
    assert_eq!(
        report["raw"]["pixels"].as_u64().unwrap(),
        pixels,
        "{report}"
    );

    // Called again: both stages found done, the same maps.
    let before = std::fs::read(out.join("raw/000001_10/disparity.pfm")).unwrap();
    let o = adapt(&pairs, &starts, &out, "2", &[]);
    assert!(o.status.success(), "second adapt failed: {}", stderr(&o));
    let said = stdout(&o);
    assert!(said.contains("synthetic start: done before"), "{said}");
    assert!(said.contains("adaptation: done before"), "{said}");
    assert_eq!(
        std::fs::read(out.join("raw/000001_10/disparity.pfm")).unwrap(),
        before
    );

    // Another output folder shares the start.
    let o = adapt(&pairs, &starts, &dir.join("out2"), "1", &[]);
    assert!(o.status.success(), "third adapt failed: {}", stderr(&o));
    assert!(
        stdout(&o).contains("synthetic start: done before"),
        "{}",
        stdout(&o)
    );

    // Other settings into the first folder: refused, naming it.
    let o = adapt(&pairs, &starts, &out, "3", &[]);
    assert_refused(
        "other settings",
        &o,
        &["holds a run with other settings", "train"],
    );
}

#[test]
fn adapt_from_scratch_makes_no_start_and_a_refinement_seeing_the_image_its_own() {
    let dir = temp_dir("adapt-scratch");
    let pairs = pairs_folder(&dir, 2);
    let data = format!("pairs:{}", s(&pairs));
    let out = dir.join("scratch");
    let o = run(
        "adapt",
        &[
            "--data",
            &data,
            "--scratch",
            "--steps",
            "2",
            "--crop",
            "64x128",
            "--out",
            s(&out),
            "--quiet",
        ],
    );
    assert!(o.status.success(), "adapt --scratch failed: {}", stderr(&o));
    assert!(!stdout(&o).contains("synthetic start"), "{}", stdout(&o));
    assert!(out
        .join("train/checkpoints/step-0000002.safetensors")
        .is_file());
    assert!(out.join("raw/000001_10/disparity.pfm").is_file());
    let o = run(
        "adapt",
        &["--data", &data, "--scratch", "--start-steps", "5"],
    );
    assert!(
        !o.status.success(),
        "--scratch with --start-steps was taken"
    );
    assert!(
        stderr(&o).contains("'--scratch' cannot be used with '--start-steps"),
        "{}",
        stderr(&o)
    );

    // A refinement that sees the image needs a start of that network: one
    // of its own, beside the SPEC network's.
    let starts = dir.join("starts");
    let o = adapt(
        &pairs,
        &starts,
        &dir.join("image"),
        "1",
        &["--refine-image"],
    );
    assert!(
        o.status.success(),
        "adapt --refine-image failed: {}",
        stderr(&o)
    );
    let start =
        starts.join("tiny-refineimage-seed0-5scenes-2steps/checkpoints/step-0000002.safetensors");
    assert!(start.is_file(), "{}", stdout(&o));
    let adapted = dir.join("image/train/checkpoints/step-0000001.safetensors");
    let w = layers::checkpoint::Checkpoint::read(&adapted)
        .unwrap()
        .tensor("refine.inp.conv.weight")
        .unwrap()
        .shape()
        .to_vec();
    assert_eq!(w, [8, 12, 3, 3]);
}

#[test]
fn bad_pairs_and_bad_starts_are_refused_before_anything_is_trained() {
    let dir = temp_dir("adapt-bad");
    let pairs = pairs_folder(&dir, 2);
    let starts = dir.join("starts");
    let missing = dir.join("no-such-folder");
    let o = adapt(&missing, &starts, &dir.join("out"), "2", &[]);
    assert_refused("missing folder", &o, &["no-such-folder"]);
    let o = adapt(&pairs, &starts, &dir.join("out"), "0", &[]);
    assert_refused("no steps", &o, &["--steps"]);
    assert!(!starts.exists(), "a refused call made a start");

    let data = format!("pairs:{}", s(&pairs));
    let bad_start = dir.join("start.safetensors");
    std::fs::write(&bad_start, b"not a checkpoint").unwrap();
    let o = run(
        "adapt",
        &[
            "--data",
            &data,
            "--start",
            s(&bad_start),
            "--out",
            s(&dir.join("out")),
        ],
    );
    assert_refused("bad start", &o, &["--start", "start.safetensors"]);
    let o = run("adapt", &["--data", "synthetic"]);
    assert_refused("not pairs", &o, &["--data", "pairs:DIR"]);
    assert!(
        !dir.join("out").exists(),
        "a refused call wrote its output folder"
    );
}

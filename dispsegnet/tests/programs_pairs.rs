//! The acceptance, end to end with tiny steps: `train --data
//! pairs:DIR` on a folder of JPEG pairs, then `infer` on a new pair (and on
//! the folder), `eval` of the checkpoint and of written disparity maps;
//! bad folders and misplaced flags refused in one line naming what is
//! wrong.

mod support;

use std::path::{Path, PathBuf};

use dispsegnet::data::pfm::read_pfm;
use support::{assert_refused, run, stderr, temp_dir, tiny_kitti};

/// A folder `left/`, `right/` (JPEG) and `disp/` (KITTI 16-bit PNG) of the
/// first `n` of `count` generated 64×128 scenes; returns it and the
/// KITTI-layout folder they came from.
fn jpeg_pairs(root: &Path, count: usize, n: usize) -> (PathBuf, PathBuf) {
    jpeg_pairs_of(root, count, n, (64, 128))
}

/// `jpeg_pairs` of scenes of `h × w`.
fn jpeg_pairs_of(
    root: &Path,
    count: usize,
    n: usize,
    (h, w): (usize, usize),
) -> (PathBuf, PathBuf) {
    let kitti = tiny_kitti(&root.join("generated"), count, h, w);
    let pairs = root.join("pairs");
    for sub in ["left", "right", "disp"] {
        std::fs::create_dir_all(pairs.join(sub)).unwrap();
    }
    let mut names: Vec<PathBuf> = std::fs::read_dir(kitti.join("image_2"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    for left in names.iter().take(n) {
        let stem = left.file_stem().unwrap().to_str().unwrap();
        for (from, to) in [("image_2", "left"), ("image_3", "right")] {
            let img = image::open(kitti.join(from).join(format!("{stem}.png"))).unwrap();
            img.to_rgb8()
                .save_with_format(
                    pairs.join(to).join(format!("{stem}.jpg")),
                    image::ImageFormat::Jpeg,
                )
                .unwrap();
        }
        std::fs::copy(
            kitti.join("disp_occ_0").join(format!("{stem}.png")),
            pairs.join("disp").join(format!("{stem}.png")),
        )
        .unwrap();
    }
    (pairs, kitti)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn train_on_jpeg_pairs_then_infer_on_a_new_pair() {
    let dir = temp_dir("pairs-e2e");
    let (pairs, kitti) = jpeg_pairs(&dir, 5, 4);
    let data = format!("pairs:{}", s(&pairs));
    let out = dir.join("run");
    let o = run(
        "train",
        &[
            "--data",
            &data,
            "--val",
            "000003_10",
            "--crop",
            "64x128",
            "--steps",
            "2",
            "--checkpoint-every",
            "2",
            "--validate-every",
            "2",
            "--val-pairs",
            "1",
            "--quiet",
            "--out",
            s(&out),
        ],
    );
    assert!(o.status.success(), "train failed: {}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    // The named pair is the validation split, and it has ground truth.
    assert_eq!(summary["validation_pairs"], 1);
    assert!(summary["d1_all"].is_number(), "{summary}");
    let ckpt = summary["checkpoint"].as_str().unwrap().to_string();

    // A new pair the run never saw (the fifth generated scene), as JPEG,
    // at half the size inside the network and full size outside.
    let new_left = dir.join("new_left.jpg");
    let new_right = dir.join("new_right.jpg");
    for (from, to) in [("image_2", &new_left), ("image_3", &new_right)] {
        image::open(kitti.join(from).join("000004_10.png"))
            .unwrap()
            .to_rgb8()
            .save_with_format(to, image::ImageFormat::Jpeg)
            .unwrap();
    }
    let inferred = dir.join("infer");
    let o = run(
        "infer",
        &[
            "--left",
            s(&new_left),
            "--right",
            s(&new_right),
            "--checkpoint",
            &ckpt,
            "--out",
            s(&inferred),
            "--scale",
            "0.5",
            "--gt",
            s(&kitti.join("disp_occ_0/000004_10.png")),
        ],
    );
    assert!(o.status.success(), "infer failed: {}", stderr(&o));
    for f in [
        "disparity.png",
        "disparity.pfm",
        "disparity_color.png",
        "segmentation.png",
        "error.png",
        "points.ply",
    ] {
        assert!(inferred.join(f).is_file(), "{f} missing");
    }
    let (d, channels) = read_pfm(&inferred.join("disparity.pfm")).unwrap();
    assert_eq!((d.width, d.height, channels), (128, 64, 1));
    assert!(d.data.iter().all(|v| v.is_finite()));

    // Every validation pair of the folder, then the checkpoint's figures and
    // those of the maps infer wrote: the same predictions, the same D1.
    let batch = dir.join("batch");
    let o = run(
        "infer",
        &[
            "--batch",
            &data,
            "--val",
            "000003_10",
            "--split",
            "val",
            "--checkpoint",
            &ckpt,
            "--out",
            s(&batch),
        ],
    );
    assert!(o.status.success(), "infer --batch failed: {}", stderr(&o));
    assert!(batch.join("000003_10/disparity.pfm").is_file());
    let figures = |args: &[&str]| -> serde_json::Value {
        let json = dir.join("eval.json");
        let mut all = vec!["--data", &data, "--val", "000003_10", "--out", s(&json)];
        all.extend(args);
        let o = run("eval", &all);
        assert!(o.status.success(), "eval failed: {}", stderr(&o));
        let printed = String::from_utf8_lossy(&o.stdout).to_string();
        for column in ["bad-1.0", "bad-2.0", "bad-4.0", "D1-all", "EPE px"] {
            assert!(printed.contains(column), "{column} not printed: {printed}");
        }
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    let from_checkpoint = figures(&["--checkpoint", &ckpt]);
    let from_maps = figures(&["--predicted", s(&batch)]);
    for key in ["d1_all", "bad1", "bad2", "bad4", "epe"] {
        let (a, b) = (
            from_checkpoint["raw"][key].as_f64().unwrap(),
            from_maps["raw"][key].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() < 1e-6,
            "{key}: {a} from the checkpoint, {b} from the maps"
        );
    }
    assert_eq!(from_maps["pairs"], 1);

    // The levers of docs/real-pairs.md train on the same folder: the
    // occlusion-aware terms are logged under their names.
    let levers = dir.join("levers");
    let o = run(
        "train",
        &[
            "--data",
            &data,
            "--crop",
            "64x128",
            "--steps",
            "1",
            "--quiet",
            "--out",
            s(&levers),
            "--occlusion-mask",
            "--maxdisp",
            "128",
            "--crop-scales",
            "1,0.5",
        ],
    );
    assert!(
        o.status.success(),
        "train with the levers failed: {}",
        stderr(&o)
    );
    let log = std::fs::read_to_string(levers.join("log.jsonl")).unwrap();
    for name in [
        "init.occluded_photometric.left",
        "ref.occluded_photometric.right",
    ] {
        assert!(log.contains(name), "{name} not in the log");
    }
    assert!(
        !log.contains("\"ref.photometric.left\""),
        "the plain term is replaced"
    );
}

#[test]
fn a_run_on_pairs_at_half_size_resumes_exactly_with_its_options() {
    // Pairs of 128×256 read at half size, with a validation pair named
    // (not the default last fifth): a resume that lost either option
    // would train on other pairs, or refuse.
    let dir = temp_dir("pairs-resume");
    jpeg_pairs_of(&dir.join("work"), 5, 5, (128, 256));
    support::resume::resumes_are_exact(
        &dir,
        &[
            "--data",
            "pairs:pairs",
            "--scale",
            "0.5",
            "--val",
            "000001_10",
        ],
        &[
            &[],
            &["--scale", "0.5"],
            &["--val", "000001_10"],
            &["--data", "pairs:../work/pairs"],
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ablation_trains_and_measures_on_a_folder_of_pairs() {
    // Its validation opens the folder as training does: as pairs, with
    // their options (--val names the one validation pair).
    let dir = temp_dir("pairs-ablation");
    let (pairs, _) = jpeg_pairs(&dir, 5, 5);
    let data = format!("pairs:{}", s(&pairs));
    let out = dir.join("out");
    let o = run(
        "ablation",
        &[
            "--data",
            &data,
            "--val",
            "000001_10",
            "--rows",
            "1",
            "--seeds",
            "1",
            "--steps",
            "1",
            "--crop",
            "64x128",
            "--out",
            s(&out),
        ],
    );
    assert!(o.status.success(), "ablation failed: {}", stderr(&o));
    let md = std::fs::read_to_string(out.join("ablation.md")).unwrap();
    assert!(md.contains("\n| 1 |"), "row 1 missing: {md}");
    assert!(
        md.contains("validation: 000001_10"),
        "not measured on the pair named: {md}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_pair_folders_and_misplaced_flags_are_refused_in_one_line() {
    let dir = temp_dir("pairs-bad");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = dir.join("out");
    let common = ["--steps", "1", "--quiet", "--out", s(&out)];
    let train = |more: &[&str]| {
        let mut a: Vec<&str> = more.to_vec();
        a.extend(common);
        run("train", &a)
    };
    let empty_data = format!("pairs:{}", s(&empty));
    assert_refused(
        "empty folder",
        &train(&["--data", &empty_data]),
        &[s(&empty), "no stereo pairs"],
    );
    assert_refused(
        "pairs: without a folder",
        &train(&["--data", "pairs:"]),
        &["pairs:"],
    );
    assert_refused(
        "--scale with generated data",
        &train(&["--scale", "0.5"]),
        &["--scale", "only with --data pairs:DIR"],
    );
    let unmatched = dir.join("unmatched");
    std::fs::create_dir_all(unmatched.join("left")).unwrap();
    std::fs::create_dir_all(unmatched.join("right")).unwrap();
    image::RgbImage::new(8, 4)
        .save(unmatched.join("left/a.png"))
        .unwrap();
    let data = format!("pairs:{}", s(&unmatched));
    assert_refused(
        "unmatched left image",
        &train(&["--data", &data]),
        &["left/a.png", "no matching right image"],
    );
    let ckpt = dir.join("tiny.safetensors");
    support::tiny_checkpoint(&ckpt);
    let o = run(
        "eval",
        &[
            "--checkpoint",
            s(&ckpt),
            "--data",
            &data,
            "--out",
            s(&dir.join("e.json")),
        ],
    );
    assert_refused("eval of an unmatched folder", &o, &["left/a.png"]);
    let o = run(
        "infer",
        &[
            "--batch",
            &data,
            "--checkpoint",
            s(&ckpt),
            "--out",
            s(&dir.join("i")),
        ],
    );
    assert_refused("infer --batch of an unmatched folder", &o, &["left/a.png"]);
    assert!(!out.join("summary.json").exists());
}

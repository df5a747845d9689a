//! Tests of the data module: exact synthetic ground truth, readers on
//! generated and hand-written folders, every bad-input error, the loader.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use super::labels::id;
use super::png_io::{write_gray16, write_gray8, write_rgb8};
use super::synth::{generate, write_dataset, SynthConfig, SynthPair};
use super::*;

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A fresh, empty folder under the system temp dir.
fn temp_dir(name: &str) -> PathBuf {
    let k = COUNTER.fetch_add(1, Ordering::Relaxed);
    let p = std::env::temp_dir().join(format!("dispsegnet_data_{name}_{}_{k}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

fn small_cfg() -> SynthConfig {
    SynthConfig::new(128, 256)
}

/// Mean absolute error (grey levels) of the left image against the right
/// image warped by the left ground truth, on non-occluded pixels away from
/// depth, label and texture edges; and the share of pixels used.
fn warp_error(p: &SynthPair) -> (f64, f64) {
    let (h, w) = (p.height, p.width);
    let px = |img: &[u8], x: usize, y: usize, c: usize| img[3 * (y * w + x) + c] as f64;
    let mut sum = 0.0;
    let mut n = 0usize;
    let mut noc = 0usize;
    for y in 1..h - 1 {
        for x in 2..w - 2 {
            let d = p.disp_noc[y * w + x] as f64;
            if d <= 0.0 {
                continue;
            }
            noc += 1;
            let xr = x as f64 - d;
            if xr < 1.0 || xr > (w - 2) as f64 {
                continue;
            }
            // Away from depth and label edges, in both views.
            let lab = p.labels_left[y * w + x];
            let mut clean = true;
            for yy in y - 1..=y + 1 {
                for xx in x - 2..=x + 2 {
                    let dd = p.disp_noc[yy * w + xx] as f64;
                    if dd <= 0.0 || (dd - d).abs() > 0.5 || p.labels_left[yy * w + xx] != lab {
                        clean = false;
                    }
                }
            }
            let xr0 = xr.floor() as usize;
            for xx in xr0.saturating_sub(1)..=(xr0 + 2).min(w - 1) {
                if p.labels_right[y * w + xx] != lab {
                    clean = false;
                }
            }
            // Away from texture edges (lane markings, windows, light/plate).
            for c in 0..3 {
                let g = (px(&p.left, x + 1, y, c) - px(&p.left, x - 1, y, c)).abs() / 2.0;
                if g > 12.0 {
                    clean = false;
                }
            }
            if !clean {
                continue;
            }
            let a = xr - xr0 as f64;
            for c in 0..3 {
                let v0 = px(&p.right, xr0, y, c);
                let v1 = px(&p.right, (xr0 + 1).min(w - 1), y, c);
                let warped = v0 + (v1 - v0) * a;
                sum += (warped - px(&p.left, x, y, c)).abs();
            }
            n += 3;
        }
    }
    (sum / n.max(1) as f64, n as f64 / 3.0 / noc.max(1) as f64)
}

#[test]
fn synth_warp_reproduces_left_on_noc() {
    let cfg = small_cfg();
    for i in 0..4 {
        let p = generate(&cfg, 11, i);
        let (mae, used) = warp_error(&p);
        eprintln!(
            "pair {i}: warp MAE {mae:.3} grey levels on {:.0}% of noc pixels",
            used * 100.0
        );
        assert!(mae < 1.0, "pair {i}: MAE {mae}");
        assert!(used > 0.5, "pair {i}: only {used} of noc pixels checked");
    }
}

#[test]
fn synth_warp_exact_at_full_size() {
    let p = generate(&SynthConfig::default(), 3, 0);
    let (mae, used) = warp_error(&p);
    eprintln!("256x512: warp MAE {mae:.3} on {:.0}%", used * 100.0);
    assert!(mae < 1.0 && used > 0.5);
}

#[test]
fn synth_labels_line_up() {
    let cfg = small_cfg();
    for i in 0..4 {
        let p = generate(&cfg, 5, i);
        let w = p.width;
        let (mut same, mut n) = (0usize, 0usize);
        for y in 0..p.height {
            for x in 0..w {
                let d = p.disp_noc[y * w + x] as f64;
                if d <= 0.0 {
                    continue;
                }
                let xr = (x as f64 - d).round();
                if xr < 0.0 {
                    continue;
                }
                n += 1;
                if p.labels_right[y * w + xr as usize] == p.labels_left[y * w + x] {
                    same += 1;
                }
            }
        }
        let share = same as f64 / n as f64;
        assert!(share > 0.97, "pair {i}: labels agree on {share}");
    }
}

#[test]
fn synth_ground_truth_is_consistent() {
    let cfg = small_cfg();
    let z_min = cfg.focal() * cfg.baseline / (cfg.max_disp - 1.0);
    for i in 0..4 {
        let p = generate(&cfg, 9, i);
        let n = p.width * p.height;
        let mut labels_seen = std::collections::HashSet::new();
        for k in 0..n {
            let (occ, noc, lab) = (p.disp_occ[k], p.disp_noc[k], p.labels_left[k]);
            labels_seen.insert(lab);
            assert!(
                occ >= 0.0 && (occ as f64) <= cfg.max_disp - 1.0,
                "disparity {occ} out of range"
            );
            // Sky: no ground truth; everything else has it.
            assert_eq!(
                lab == id::SKY,
                occ == 0.0,
                "pixel {k}: label {lab} disparity {occ}"
            );
            // noc is a subset of occ with the same values.
            assert!(noc == 0.0 || noc == occ);
            assert!(label_to_train_ok(lab));
        }
        assert!(labels_seen.contains(&id::ROAD));
        let n_noc = p.disp_noc.iter().filter(|&&d| d > 0.0).count();
        let n_occ = p.disp_occ.iter().filter(|&&d| d > 0.0).count();
        assert!(
            n_noc < n_occ && n_noc as f64 > 0.8 * n_occ as f64,
            "noc {n_noc} occ {n_occ}"
        );
        assert!(z_min > 0.0);
    }
}

fn label_to_train_ok(l: u8) -> bool {
    labels::label_to_train(l).is_some_and(|t| t != labels::IGNORE)
}

#[test]
fn synth_is_deterministic() {
    let cfg = SynthConfig::new(64, 128);
    let a = generate(&cfg, 42, 3);
    let b = generate(&cfg, 42, 3);
    assert_eq!(a.left, b.left);
    assert_eq!(a.right, b.right);
    assert_eq!(a.disp_occ, b.disp_occ);
    assert_eq!(a.labels_left, b.labels_left);
    let c = generate(&cfg, 43, 3);
    assert_ne!(a.left, c.left);
    let d = generate(&cfg, 42, 4);
    assert_ne!(a.left, d.left);
}

#[test]
fn synth_respects_max_disp_and_camera() {
    for (max_disp, focal, baseline) in [
        (32.0, None, 0.54),
        (64.0, Some(200.0), 0.3),
        (128.0, None, 0.54),
    ] {
        let cfg = SynthConfig {
            height: 64,
            width: 128,
            max_disp,
            focal,
            baseline,
        };
        for i in 0..3 {
            let p = generate(&cfg, 1, i);
            let m = p.disp_occ.iter().cloned().fold(0.0f32, f32::max);
            assert!((m as f64) < max_disp, "max disparity {m} >= {max_disp}");
            assert!(m > 1.0);
            assert_eq!(p.calib.focal, cfg.focal());
            assert_eq!(p.calib.baseline, baseline);
            assert_eq!((p.calib.cx, p.calib.cy), (63.5, 31.5));
        }
    }
    assert!(SynthConfig {
        max_disp: 1.0,
        ..SynthConfig::default()
    }
    .validate()
    .is_err());
}

#[test]
fn generated_set_loads_through_kitti_reader() {
    let dir = temp_dir("synthset");
    let cfg = SynthConfig::new(64, 128);
    let count = AtomicUsize::new(0);
    let data = write_dataset(&dir, &cfg, 5, 7, &|| {
        count.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(count.load(Ordering::Relaxed), 5);
    let ds = KittiDataset::open(&dir, Split::All).unwrap();
    assert_eq!(ds.dir(), data.as_path());
    assert_eq!(ds.len(), 5);
    assert!(ds.has_disparity() && ds.has_labels());
    let calib = ds.calib().unwrap();
    assert!((calib.focal - cfg.focal()).abs() < 1e-9 && calib.baseline == cfg.baseline);
    for i in 0..5 {
        let s = ds.get(i).unwrap();
        let pair = generate(&cfg, 7, i as u64);
        // calib.txt holds every pair's camera.
        assert_eq!(pair.calib, calib);
        let mem = pair.to_sample(&synth::pair_name(i));
        assert_eq!(s.name, format!("{i:06}_10"));
        assert_eq!(s, mem, "sample {i} differs from the in-memory one");
        assert!(s.left.iter().all(|v| (-1.0..=1.0).contains(v)));
    }
    // Split: 5 pairs → last 1 is validation.
    assert_eq!(KittiDataset::open(&dir, Split::Train).unwrap().len(), 4);
    let val = KittiDataset::open(&dir, Split::Val).unwrap();
    assert_eq!(val.len(), 1);
    assert_eq!(val.name(0), "000004_10");
    let boxed = open_dataset(&dir, Split::All).unwrap();
    assert_eq!(boxed.len(), 5);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Writes a hand-made KITTI folder of `n` 8×12 pairs.
fn write_kitti(root: &Path, n: usize, disp: bool, sem: bool) {
    let (w, h) = (12, 8);
    for i in 0..n {
        let name = format!("{i:06}_10.png");
        let left: Vec<u8> = (0..w * h * 3).map(|k| (k * 7 + i) as u8).collect();
        let right: Vec<u8> = (0..w * h * 3).map(|k| (k * 5 + i) as u8).collect();
        write_rgb8(&root.join("image_2").join(&name), &left, w, h).unwrap();
        write_rgb8(&root.join("image_3").join(&name), &right, w, h).unwrap();
        // KITTI also ships the _11 frames; they must be skipped.
        write_rgb8(
            &root.join("image_2").join(format!("{i:06}_11.png")),
            &left,
            w,
            h,
        )
        .unwrap();
        if disp {
            let d: Vec<u16> = (0..w * h).map(|k| (k as u16 % 5) * 256 + 128).collect();
            write_gray16(&root.join("disp_occ_0").join(&name), &d, w, h).unwrap();
            let dn: Vec<u16> = d.iter().map(|&v| if v > 600 { v } else { 0 }).collect();
            write_gray16(&root.join("disp_noc_0").join(&name), &dn, w, h).unwrap();
        }
        if sem {
            let l: Vec<u8> = (0..w * h)
                .map(|k| [7u8, 8, 26, 23, 0, 255][k % 6])
                .collect();
            write_gray8(&root.join("semantic").join(&name), &l, w, h).unwrap();
        }
    }
}

#[test]
fn hand_written_kitti_with_ground_truth_loads() {
    let root = temp_dir("kitti_gt");
    write_kitti(&root.join("training"), 3, true, true);
    let ds = KittiDataset::open(&root, Split::All).unwrap();
    assert_eq!(ds.len(), 3);
    assert!(ds.has_disparity() && ds.has_labels());
    assert!(ds.calib().is_none());
    let s = ds.get(1).unwrap();
    assert_eq!((s.height, s.width), (8, 12));
    assert_eq!(s.left.len(), 3 * 8 * 12);
    // Pixel 0 of pair 1: left (1, 1, 2)·7+1 → channel 0 value 1.
    assert!((s.left[0] - (1.0 / 127.5 - 1.0)).abs() < 1e-6);
    let occ = s.disp_occ.as_ref().unwrap();
    assert_eq!(occ[0], 0.5);
    assert_eq!(occ[3], 3.5);
    let noc = s.disp_noc.as_ref().unwrap();
    assert_eq!(noc[0], 0.0);
    assert_eq!(noc[3], 3.5);
    let l = s.labels.as_ref().unwrap();
    assert_eq!(&l[..6], &[0, 1, 13, 10, 255, 255]);
    assert_eq!(s.name, "000001_10");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn hand_written_kitti_without_ground_truth_loads() {
    let root = temp_dir("kitti_nogt");
    write_kitti(&root, 2, false, false);
    let ds = KittiDataset::open(&root, Split::All).unwrap();
    assert_eq!(ds.len(), 2);
    assert!(!ds.has_disparity() && !ds.has_labels());
    let s = ds.get(0).unwrap();
    assert!(s.disp_occ.is_none() && s.disp_noc.is_none() && s.labels.is_none());
    assert!(!s.has_disparity());
    let _ = std::fs::remove_dir_all(&root);
}

fn err_text<T: std::fmt::Debug>(r: Result<T, DataError>) -> (DataError, String) {
    let e = r.expect_err("expected an error");
    let s = e.to_string();
    (e, s)
}

#[test]
fn bad_inputs_give_named_errors() {
    // Missing folder.
    let root = temp_dir("bad_missing");
    write_rgb8(&root.join("image_2/000000_10.png"), &[0; 12], 2, 2).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All));
    assert!(matches!(e, DataError::MissingDir { .. }), "{s}");
    assert!(s.contains("image_3"), "{s}");
    let (e, _) = err_text(KittiDataset::open(&root.join("nope"), Split::All));
    assert!(matches!(e, DataError::MissingDir { .. }));

    // Left without right.
    let root = temp_dir("bad_pair");
    write_kitti(&root, 2, false, false);
    std::fs::remove_file(root.join("image_3/000001_10.png")).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All));
    assert!(matches!(e, DataError::MissingPair { .. }), "{s}");
    assert!(s.contains("000001_10.png"), "{s}");

    // Missing ground-truth file where the folder exists.
    let root = temp_dir("bad_gtfile");
    write_kitti(&root, 2, true, false);
    std::fs::remove_file(root.join("disp_noc_0/000000_10.png")).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All));
    assert!(
        matches!(e, DataError::MissingFile { .. }) && s.contains("disp_noc_0"),
        "{s}"
    );

    // Left and right of different sizes.
    let root = temp_dir("bad_size");
    write_kitti(&root, 1, false, false);
    write_rgb8(&root.join("image_3/000000_10.png"), &[0; 3 * 10 * 8], 10, 8).unwrap();
    let ds = KittiDataset::open(&root, Split::All).unwrap();
    let (e, s) = err_text(ds.get(0));
    assert!(matches!(e, DataError::SizeMismatch { .. }), "{s}");
    assert!(
        s.contains("image_3") && s.contains("10x8") && s.contains("12x8"),
        "{s}"
    );

    // Disparity of a different size.
    let root = temp_dir("bad_dsize");
    write_kitti(&root, 1, true, false);
    write_gray16(&root.join("disp_occ_0/000000_10.png"), &[0; 6], 3, 2).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(e, DataError::SizeMismatch { .. }) && s.contains("disp_occ_0"),
        "{s}"
    );

    // Not a PNG.
    let root = temp_dir("bad_notpng");
    write_kitti(&root, 1, false, false);
    std::fs::write(
        root.join("image_2/000000_10.png"),
        b"\xff\xd8\xff\xe0 JFIF not png",
    )
    .unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(e, DataError::NotPng { .. }) && s.contains("image_2"),
        "{s}"
    );

    // Truncated PNG.
    let root = temp_dir("bad_trunc");
    write_kitti(&root, 1, false, false);
    let p = root.join("image_3/000000_10.png");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(e, DataError::Decode { .. }) && s.contains("image_3"),
        "{s}"
    );

    // 16-bit image where 8-bit is expected.
    let root = temp_dir("bad_depth16");
    write_kitti(&root, 1, false, false);
    write_gray16(&root.join("image_2/000000_10.png"), &[1000; 96], 12, 8).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(e, DataError::WrongDepth { .. }) && s.contains("16-bit"),
        "{s}"
    );

    // 8-bit disparity where 16-bit is expected.
    let root = temp_dir("bad_depth8");
    write_kitti(&root, 1, true, false);
    write_gray8(&root.join("disp_occ_0/000000_10.png"), &[3; 96], 12, 8).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(e, DataError::WrongDepth { .. }) && s.contains("disp_occ_0"),
        "{s}"
    );

    // RGB label map where 8-bit greyscale is expected.
    let root = temp_dir("bad_labelrgb");
    write_kitti(&root, 1, false, true);
    write_rgb8(&root.join("semantic/000000_10.png"), &[7; 288], 12, 8).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(e, DataError::WrongDepth { .. }) && s.contains("semantic"),
        "{s}"
    );

    // Label id out of range.
    let root = temp_dir("bad_label");
    write_kitti(&root, 1, false, true);
    let mut l = vec![7u8; 96];
    l[2 * 12 + 5] = 40;
    write_gray8(&root.join("semantic/000000_10.png"), &l, 12, 8).unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All).unwrap().get(0));
    assert!(
        matches!(
            e,
            DataError::LabelOutOfRange {
                id: 40,
                x: 5,
                y: 2,
                ..
            }
        ),
        "{s}"
    );
    assert!(s.contains("semantic") && s.contains("40"), "{s}");

    // Empty folder.
    let root = temp_dir("bad_empty");
    std::fs::create_dir_all(root.join("image_2")).unwrap();
    std::fs::create_dir_all(root.join("image_3")).unwrap();
    let (e, _) = err_text(KittiDataset::open(&root, Split::All));
    assert!(matches!(e, DataError::Empty { .. }));

    // Bad calibration file.
    let root = temp_dir("bad_calib");
    write_kitti(&root, 1, false, false);
    std::fs::write(root.join("calib.txt"), "focal: abc\n").unwrap();
    let (e, s) = err_text(KittiDataset::open(&root, Split::All));
    assert!(
        matches!(e, DataError::BadCalib { .. }) && s.contains("calib.txt"),
        "{s}"
    );

    // Cityscapes: left image with no right one; missing right folder.
    let root = temp_dir("bad_cs");
    let l = root.join("leftImg8bit/train/aachen/aachen_000000_000019_leftImg8bit.png");
    write_rgb8(&l, &[0; 12], 2, 2).unwrap();
    let (e, s) = err_text(CityscapesDataset::open(&root, "train"));
    assert!(
        matches!(e, DataError::MissingDir { .. }) && s.contains("rightImg8bit"),
        "{s}"
    );
    std::fs::create_dir_all(root.join("rightImg8bit/train/aachen")).unwrap();
    let (e, s) = err_text(CityscapesDataset::open(&root, "train"));
    assert!(
        matches!(e, DataError::MissingPair { .. }) && s.contains("rightImg8bit"),
        "{s}"
    );
}

#[test]
fn hand_written_cityscapes_loads_and_maps_labels() {
    let root = temp_dir("cityscapes");
    let (w, h) = (8, 4);
    for (city, stem) in [
        ("aachen", "aachen_000000_000019"),
        ("bremen", "bremen_000001_000019"),
    ] {
        let left: Vec<u8> = vec![200; w * h * 3];
        let right: Vec<u8> = vec![10; w * h * 3];
        write_rgb8(
            &root.join(format!("leftImg8bit/val/{city}/{stem}_leftImg8bit.png")),
            &left,
            w,
            h,
        )
        .unwrap();
        write_rgb8(
            &root.join(format!("rightImg8bit/val/{city}/{stem}_rightImg8bit.png")),
            &right,
            w,
            h,
        )
        .unwrap();
        let ids: Vec<u8> = (0..w * h).map(|k| (k % 34) as u8).collect();
        write_gray8(
            &root.join(format!("gtFine/val/{city}/{stem}_gtFine_labelIds.png")),
            &ids,
            w,
            h,
        )
        .unwrap();
        // Other gtFine files must be ignored.
        write_gray8(
            &root.join(format!("gtFine/val/{city}/{stem}_gtFine_instanceIds.png")),
            &ids,
            w,
            h,
        )
        .unwrap();
    }
    let ds = CityscapesDataset::open(&root, "val").unwrap();
    assert_eq!(ds.len(), 2);
    assert!(ds.has_labels() && !ds.has_disparity());
    assert_eq!(ds.name(1), "bremen_000001_000019");
    let s = ds.get(0).unwrap();
    let l = s.labels.unwrap();
    let expect: Vec<u8> = (0..w * h)
        .map(|k| labels::label_to_train((k % 34) as u8).unwrap())
        .collect();
    assert_eq!(l, expect);
    assert_eq!(l[7], 0);
    assert_eq!(l[26], 13);
    assert_eq!(l[0], 255);
    assert!((s.left[0] - (200.0 / 127.5 - 1.0)).abs() < 1e-6);
    assert!((s.right[5] - (10.0 / 127.5 - 1.0)).abs() < 1e-6);
    let boxed = open_dataset(&root, Split::Val).unwrap();
    assert_eq!(boxed.len(), 2);
    // Without gtFine: unlabelled.
    std::fs::remove_dir_all(root.join("gtFine")).unwrap();
    let ds = CityscapesDataset::open(&root, "val").unwrap();
    assert!(!ds.has_labels() && ds.get(1).unwrap().labels.is_none());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn cityscapes_splits_read_their_folders_and_all_reads_both() {
    let root = temp_dir("cityscapes-splits");
    let (w, h) = (8, 4);
    for (split, n) in [("train", 2), ("val", 1)] {
        for k in 0..n {
            let stem = format!("aachen_{k:06}_000019");
            let at = |kind: &str, suffix: &str| {
                root.join(format!("{kind}/{split}/aachen/{stem}_{suffix}.png"))
            };
            write_rgb8(
                &at("leftImg8bit", "leftImg8bit"),
                &vec![100; w * h * 3],
                w,
                h,
            )
            .unwrap();
            write_rgb8(
                &at("rightImg8bit", "rightImg8bit"),
                &vec![90; w * h * 3],
                w,
                h,
            )
            .unwrap();
        }
    }
    let open = |s: Split| open_dataset(&root, s).unwrap();
    assert_eq!(open(Split::Train).len(), 2);
    assert_eq!(open(Split::Val).len(), 1);
    // `all` is every pair (it read the train folder alone before).
    let all = open(Split::All);
    assert_eq!(all.len(), 3);
    assert!(
        all.source()
            .contains("leftImg8bit/train + leftImg8bit/val, 3 pairs"),
        "{}",
        all.source()
    );
    assert!(open(Split::Val)
        .source()
        .contains("leftImg8bit/val, 1 pairs"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn split_ranges() {
    assert_eq!(Split::Train.range(200), 0..160);
    assert_eq!(Split::Val.range(200), 160..200);
    assert_eq!(Split::All.range(200), 0..200);
    assert_eq!(Split::Val.range(10), 8..10);
    assert_eq!(Split::Val.range(2), 2..2);
    assert_eq!("val".parse::<Split>().unwrap(), Split::Val);
    assert!("x".parse::<Split>().is_err());
}

#[test]
fn crop_pads_and_keeps_alignment() {
    let s = generate(&SynthConfig::new(32, 64), 1, 0).to_sample("x");
    let c = pipeline::crop_at(&s, 4, 10, 16, 20);
    assert_eq!((c.height, c.width), (16, 20));
    let n = 32 * 64;
    assert_eq!(
        c.left[2 * 16 * 20 + 3 * 20 + 5],
        s.left[2 * n + 7 * 64 + 15]
    );
    assert_eq!(
        c.disp_occ.as_ref().unwrap()[20 + 1],
        s.disp_occ.as_ref().unwrap()[5 * 64 + 11]
    );
    // Larger than the image: images replicate, disparity 0, labels 255.
    let big = pipeline::crop_at(&s, 0, 0, 40, 70);
    assert_eq!(big.left[39 * 70 + 69], s.left[31 * 64 + 63]);
    assert_eq!(big.disp_occ.as_ref().unwrap()[39 * 70 + 69], 0.0);
    assert_eq!(big.labels.as_ref().unwrap()[39 * 70 + 69], 255);
}

#[test]
fn loader_yields_crops_in_background_deterministically() {
    let ds: Arc<dyn Dataset> =
        Arc::new(SynthDataset::new(SynthConfig::new(64, 128), 3, 5).unwrap());
    let cfg = LoaderConfig {
        crop: Some((32, 64)),
        seed: 9,
        shuffle: true,
        prefetch: 2,
        workers: 2,
        epochs: Some(2),
        start: 0,
    };
    let loader = Loader::new(Arc::clone(&ds), cfg.clone()).unwrap();
    assert_eq!(loader.total(), Some(10));
    let a: Vec<StereoSample> = loader.map(|r| r.unwrap()).collect();
    assert_eq!(a.len(), 10);
    for s in &a {
        assert_eq!((s.height, s.width), (32, 64));
        assert_eq!(s.left.len(), 3 * 32 * 64);
        assert_eq!(s.right.len(), 3 * 32 * 64);
        assert_eq!(s.disp_occ.as_ref().unwrap().len(), 32 * 64);
        assert_eq!(s.labels.as_ref().unwrap().len(), 32 * 64);
        assert!(s
            .left
            .iter()
            .chain(&s.right)
            .all(|v| (-1.0..=1.0).contains(v)));
    }
    // Each epoch visits every sample once.
    let mut names: Vec<String> = a[..5].iter().map(|s| s.name.clone()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), 5);
    // Same seed → same stream (whatever the thread timing).
    let b: Vec<StereoSample> = Loader::new(Arc::clone(&ds), cfg.clone())
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    assert_eq!(a, b);
    // One worker gives the same stream as two.
    let c: Vec<StereoSample> = Loader::new(
        Arc::clone(&ds),
        LoaderConfig {
            workers: 1,
            ..cfg.clone()
        },
    )
    .unwrap()
    .map(|r| r.unwrap())
    .collect();
    assert_eq!(a, c);
    // Started at position 3 (a resumed run): the rest of the same stream.
    let resumed = Loader::new(
        Arc::clone(&ds),
        LoaderConfig {
            start: 3,
            ..cfg.clone()
        },
    )
    .unwrap();
    assert_eq!(resumed.total(), Some(7));
    let r: Vec<StereoSample> = resumed.map(|r| r.unwrap()).collect();
    assert_eq!(r, a[3..]);
    // An endless loader can be dropped while its workers are blocked.
    let mut endless = Loader::new(
        ds,
        LoaderConfig {
            epochs: None,
            ..cfg
        },
    )
    .unwrap();
    assert!(endless.next().is_some());
    drop(endless);
}

/// A data set that counts how often it is read.
struct Counting {
    inner: SynthDataset,
    reads: AtomicUsize,
}

impl Dataset for Counting {
    fn len(&self) -> usize {
        self.inner.len()
    }
    fn get(&self, i: usize) -> Result<StereoSample, DataError> {
        self.reads.fetch_add(1, Ordering::SeqCst);
        self.inner.get(i)
    }
    fn has_disparity(&self) -> bool {
        true
    }
    fn has_labels(&self) -> bool {
        true
    }
    fn name(&self, i: usize) -> String {
        self.inner.name(i)
    }
}

#[test]
fn loader_prefetches_in_the_background_up_to_its_depth() {
    let ds = Arc::new(Counting {
        inner: SynthDataset::new(SynthConfig::new(32, 64), 1, 50).unwrap(),
        reads: AtomicUsize::new(0),
    });
    let cfg = LoaderConfig {
        crop: Some((16, 32)),
        prefetch: 3,
        workers: 2,
        ..Default::default()
    };
    let mut loader = Loader::new(ds.clone(), cfg).unwrap();
    // Nothing consumed yet: the workers fill their queues (3 each) and one
    // more sample each waits to be sent; then they block.
    let full = 2 * (3 + 1);
    let t0 = std::time::Instant::now();
    while ds.reads.load(Ordering::SeqCst) < full && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert_eq!(ds.reads.load(Ordering::SeqCst), full);
    // Taking one lets exactly one more be made.
    let s = loader.next().unwrap().unwrap();
    assert_eq!((s.height, s.width), (16, 32));
    let t0 = std::time::Instant::now();
    while ds.reads.load(Ordering::SeqCst) < full + 1 && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    assert_eq!(ds.reads.load(Ordering::SeqCst), full + 1);
}

#[test]
fn synth_dataset_splits_like_a_written_folder() {
    let cfg = SynthConfig::new(32, 64);
    let all = SynthDataset::new(cfg.clone(), 4, 10).unwrap();
    let train = SynthDataset::split(cfg.clone(), 4, 10, Split::Train).unwrap();
    let val = SynthDataset::split(cfg, 4, 10, Split::Val).unwrap();
    assert_eq!((all.len(), train.len(), val.len()), (10, 8, 2));
    assert_eq!(val.name(0), "000008_10");
    assert_eq!(val.get(1).unwrap(), all.get(9).unwrap());
    assert_eq!(train.get(3).unwrap(), all.get(3).unwrap());
    assert!(matches!(
        val.get(2),
        Err(DataError::Index { index: 2, len: 2 })
    ));
}

#[test]
fn loader_passes_errors_through() {
    let root = temp_dir("loader_err");
    write_kitti(&root, 2, false, false);
    std::fs::write(root.join("image_2/000001_10.png"), b"garbage").unwrap();
    let ds: Arc<dyn Dataset> = Arc::new(KittiDataset::open(&root, Split::All).unwrap());
    let items: Vec<_> = Loader::new(
        ds,
        LoaderConfig {
            crop: Some((4, 4)),
            shuffle: false,
            epochs: Some(1),
            ..Default::default()
        },
    )
    .unwrap()
    .collect();
    assert_eq!(items.len(), 2);
    assert!(items[0].is_ok());
    assert!(matches!(items[1], Err(DataError::NotPng { .. })));
    let _ = std::fs::remove_dir_all(&root);
}

//! Every program given bad input: unreadable, truncated and wrong-depth
//! files, data folders with missing pairs, checkpoints that are truncated,
//! of another kind or not safetensors, nonsense flag values. Each case must
//! end in a one-line message naming the file or flag and what is wrong, a
//! non-zero exit and no panic, with the user's earlier outputs (a run
//! folder, an infer folder, an eval JSON) byte-identical afterwards.
//! (`programs.rs` has the first cases: missing file, not a PNG, different
//! sizes, corrupt checkpoint, another preset, unknown names.)

mod support;

use std::path::{Path, PathBuf};

use dispsegnet::data::png_io::{write_disparity, write_gray16, write_gray8, write_rgb8};
use support::{
    assert_refused, assert_unchanged, run, snapshot, stderr, temp_dir, tiny_checkpoint, tiny_kitti,
};

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn half_of(src: &Path, dst: &Path) -> PathBuf {
    let bytes = std::fs::read(src).unwrap();
    std::fs::write(dst, &bytes[..bytes.len() / 2]).unwrap();
    dst.to_path_buf()
}

/// Files that are not checkpoints, each with what its message must say.
fn bad_checkpoints(dir: &Path, good: &Path, png: &Path) -> Vec<(String, PathBuf, &'static str)> {
    let bytes = std::fs::read(good).unwrap();
    let mut out = Vec::new();
    let mut file = |name: &str, data: &[u8], needle: &'static str| {
        let p = dir.join(name);
        std::fs::write(&p, data).unwrap();
        out.push((format!("checkpoint {name}"), p, needle));
    };
    file(
        "truncated.safetensors",
        &bytes[..bytes.len() / 2],
        "not a valid safetensors file",
    );
    file(
        "header-cut.safetensors",
        &bytes[..40],
        "not a valid safetensors file",
    );
    file("empty.safetensors", b"", "not a valid safetensors file");
    // What torch.save writes: a zip archive.
    file(
        "model.pt",
        b"PK\x03\x04\x14\x00\x00\x00\x08\x00archive/data.pkl",
        "not a valid safetensors file",
    );
    file(
        "config.json",
        br#"{"preset": "tiny"}"#,
        "not a valid safetensors file",
    );
    file(
        "image.safetensors",
        &std::fs::read(png).unwrap(),
        "not a valid safetensors file",
    );
    // A valid safetensors file of some other network.
    let w: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 2], &w).unwrap();
    let other = safetensors::serialize([("linear.weight", view)], None).unwrap();
    file("other.safetensors", &other, "tensors do not match");
    let folder = dir.join("folder.safetensors");
    std::fs::create_dir_all(&folder).unwrap();
    out.push(("checkpoint is a folder".into(), folder, "cannot read"));
    out.push((
        "checkpoint missing".into(),
        dir.join("missing.safetensors"),
        "cannot read",
    ));
    out
}

/// A file that cannot be read. Permission bits do that unless the tests
/// run as root (root reads a mode-000 file), so a folder in the file's
/// place is always tried, and mode 000 where it really blocks reading.
fn unreadable(dir: &Path, like: &Path) -> Vec<(String, PathBuf, &'static str)> {
    let folder = dir.join("folder.png");
    std::fs::create_dir_all(&folder).unwrap();
    let mut out = vec![(
        "a folder where the image should be".to_string(),
        folder,
        "directory",
    )];
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let locked = dir.join("locked.png");
        std::fs::copy(like, &locked).unwrap();
        std::fs::set_permissions(&locked, std::fs::Permissions::from_mode(0o000)).unwrap();
        if std::fs::read(&locked).is_err() {
            out.push(("mode 000 image".into(), locked, "Permission denied"));
        } else {
            eprintln!("running as root: mode 000 does not block reading; the folder case stands in for it");
        }
    }
    out
}

#[test]
fn infer_refuses_bad_images_checkpoints_and_flags() {
    let dir = temp_dir("infer");
    let kitti = tiny_kitti(&dir.join("kit"), 1, 16, 32);
    let left = kitti.join("image_2/000000_10.png");
    let right = kitti.join("image_3/000000_10.png");
    let ckpt = dir.join("tiny.safetensors");
    tiny_checkpoint(&ckpt);

    // The user's earlier results, which no failing run may touch.
    let out = dir.join("earlier-infer");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("disparity.png"), b"an earlier result").unwrap();
    std::fs::write(out.join("points.ply"), b"an earlier cloud").unwrap();
    let raw = dir.join("earlier-raw.safetensors");
    std::fs::write(&raw, b"earlier raw outputs").unwrap();
    let before = snapshot(&dir);

    let truncated = half_of(&left, &dir.join("truncated.png"));
    let deep = dir.join("deep16.png");
    write_gray16(&deep, &vec![4000u16; 16 * 32], 32, 16).unwrap();
    let gt8 = dir.join("gt8.png");
    write_gray8(&gt8, &vec![7u8; 16 * 32], 32, 16).unwrap();
    let gt_small = dir.join("gt-small.png");
    write_disparity(&gt_small, &[1.0; 64], 8, 8).unwrap();
    let mut cases: Vec<(String, Vec<String>, Vec<String>)> = Vec::new();
    let base = |l: &Path, r: &Path, c: &Path| {
        vec![
            "--left".to_string(),
            s(l),
            "--right".into(),
            s(r),
            "--checkpoint".into(),
            s(c),
            "--out".into(),
            s(&out),
        ]
    };
    let mut image_cases = vec![
        (
            "truncated PNG".to_string(),
            truncated.clone(),
            "unreadable PNG",
        ),
        ("16-bit left image".into(), deep.clone(), "16-bit greyscale"),
    ];
    image_cases.extend(unreadable(&dir, &left));
    for (case, bad, needle) in image_cases {
        cases.push((
            format!("{case} as --left"),
            base(&bad, &right, &ckpt),
            vec![s(&bad), needle.into()],
        ));
        cases.push((
            format!("{case} as --right"),
            base(&left, &bad, &ckpt),
            vec![s(&bad), needle.into()],
        ));
    }
    for (gt, needle) in [
        // An 8-bit map is ground truth only with its scale (--disp-scale).
        (&gt8, "an 8-bit disparity map: give --disp-scale"),
        (&truncated, "unreadable PNG"),
        (&gt_small, "ground truth is 8x8"),
    ] {
        let mut a = base(&left, &right, &ckpt);
        a.extend(["--gt".into(), s(gt)]);
        cases.push((format!("--gt {}", s(gt)), a, vec![s(gt), needle.into()]));
    }
    for (case, bad, needle) in bad_checkpoints(&dir, &ckpt, &left) {
        cases.push((
            case,
            base(&left, &right, &bad),
            vec![s(&bad), needle.into()],
        ));
    }
    for (flag, value, needle) in [
        ("--focal", "-1", "positive"),
        ("--focal", "abc", "not a number"),
        ("--baseline", "0", "positive"),
        ("--baseline", "nan", "positive"),
    ] {
        let mut a = base(&left, &right, &ckpt);
        a.push(format!("{flag}={value}"));
        cases.push((
            format!("{flag} {value}"),
            a,
            vec![flag.into(), needle.into()],
        ));
    }
    for (raw_arg, needle) in [
        (s(&dir.join("kit")), "is a folder"),
        (s(&dir.join("nowhere/raw.safetensors")), "does not exist"),
    ] {
        let mut a = base(&left, &right, &ckpt);
        a.extend(["--raw".into(), raw_arg]);
        cases.push((
            format!("--raw {needle}"),
            a,
            vec!["--raw".into(), needle.into()],
        ));
    }

    let out_before = snapshot(&out);
    for (case, args, needles) in &cases {
        let o = run("infer", args);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        assert_refused(case, &o, &needles);
        assert_unchanged(case, &out, &out_before);
    }
    for (p, bytes) in &before {
        assert_eq!(&std::fs::read(p).unwrap(), bytes, "{} changed", p.display());
    }
    eprintln!("infer: {} bad inputs refused", cases.len());

    // Images smaller than the network's stride of 64 are padded, not refused.
    for (w, h) in [(1, 1), (3, 2), (65, 1)] {
        let img = dir.join(format!("small-{w}x{h}.png"));
        write_rgb8(&img, &vec![90u8; 3 * w * h], w, h).unwrap();
        let small_out = dir.join(format!("small-out-{w}x{h}"));
        let mut a = base(&img, &img, &ckpt);
        a[7] = s(&small_out);
        let o = run("infer", &a);
        assert!(o.status.success(), "{w}x{h} image: {}", stderr(&o));
        assert!(small_out.join("disparity.png").is_file());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A Cityscapes root with one pair (and its label folder, empty).
fn cityscapes_without_labels(root: &Path) {
    let stem = "aachen_000000_000019";
    let px = vec![50u8; 3 * 16 * 32];
    write_rgb8(
        &root.join(format!("leftImg8bit/val/aachen/{stem}_leftImg8bit.png")),
        &px,
        32,
        16,
    )
    .unwrap();
    write_rgb8(
        &root.join(format!("rightImg8bit/val/aachen/{stem}_rightImg8bit.png")),
        &px,
        32,
        16,
    )
    .unwrap();
    std::fs::create_dir_all(root.join("gtFine/val/aachen")).unwrap();
}

#[test]
fn eval_refuses_bad_data_sets_and_flags() {
    let dir = temp_dir("eval");
    let ckpt = dir.join("tiny.safetensors");
    tiny_checkpoint(&ckpt);
    let json = dir.join("earlier-eval.json");
    std::fs::write(&json, br#"{"earlier": "figures"}"#).unwrap();

    let mut cases: Vec<(String, Vec<String>, Vec<String>)> = Vec::new();
    let with_data = |data: &Path, extra: &[&str]| {
        let mut a = vec![
            "--checkpoint".to_string(),
            s(&ckpt),
            "--data".into(),
            s(data),
            "--out".into(),
            s(&json),
        ];
        if !extra.contains(&"--split") {
            a.extend(["--split".into(), "all".into()]);
        }
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    // Each data folder broken in one way.
    let broken = |name: &str, f: &dyn Fn(&Path)| {
        let k = tiny_kitti(&dir.join(name), 2, 16, 32);
        f(&k);
        k
    };
    let k = broken("no-right", &|k| {
        std::fs::remove_file(k.join("image_3/000001_10.png")).unwrap()
    });
    cases.push((
        "left without right".into(),
        with_data(&k, &[]),
        vec![
            s(&k.join("image_3/000001_10.png")),
            "no matching right image".into(),
        ],
    ));
    for (folder, what) in [
        ("disp_occ_0", "disparity ground truth"),
        ("disp_noc_0", "disparity ground truth"),
        ("semantic", "semantic labels"),
    ] {
        let k = broken(&format!("no-{folder}"), &|k| {
            std::fs::remove_file(k.join(folder).join("000001_10.png")).unwrap()
        });
        cases.push((
            format!("{folder} file missing"),
            with_data(&k, &[]),
            vec![
                s(&k.join(folder).join("000001_10.png")),
                "missing file".into(),
                what.into(),
            ],
        ));
    }
    let k = broken("deep-image", &|k| {
        write_gray16(&k.join("image_2/000000_10.png"), &[9; 512], 32, 16).unwrap()
    });
    cases.push((
        "16-bit image in the set".into(),
        with_data(&k, &[]),
        vec![s(&k.join("image_2/000000_10.png")), "16-bit".into()],
    ));
    let k = broken("shallow-disp", &|k| {
        write_gray8(&k.join("disp_occ_0/000000_10.png"), &[9; 512], 32, 16).unwrap()
    });
    cases.push((
        "8-bit disparity in the set".into(),
        with_data(&k, &[]),
        vec![
            s(&k.join("disp_occ_0/000000_10.png")),
            "expected 16-bit greyscale".into(),
        ],
    ));
    let k = broken("truncated", &|k| {
        let p = k.join("image_3/000001_10.png");
        half_of(&p, &p);
    });
    cases.push((
        "truncated PNG in the set".into(),
        with_data(&k, &[]),
        vec![s(&k.join("image_3/000001_10.png")), "unreadable PNG".into()],
    ));
    let k = broken("sizes", &|k| {
        write_rgb8(&k.join("image_3/000000_10.png"), &[0; 3 * 8 * 8], 8, 8).unwrap()
    });
    cases.push((
        "right of another size".into(),
        with_data(&k, &[]),
        vec![s(&k.join("image_3/000000_10.png")), "differs".into()],
    ));
    let k = tiny_kitti(&dir.join("two"), 2, 16, 32);
    let mut a = with_data(&k, &[]);
    a.truncate(6); // default split: val, the last fifth of 2 pairs: none
    cases.push((
        "empty validation split".into(),
        a,
        vec![s(&k), "--split val holds no pairs".into()],
    ));
    cases.push((
        "missing data folder".into(),
        with_data(&dir.join("nowhere"), &[]),
        vec![s(&dir.join("nowhere")), "missing folder".into()],
    ));
    let cs = dir.join("cityscapes-no-labels");
    cityscapes_without_labels(&cs);
    let mut a = with_data(&cs, &[]);
    a.truncate(6);
    cases.push((
        "Cityscapes image without its labels".into(),
        a,
        vec!["gtFine".into(), "fine labels".into()],
    ));
    let cs = dir.join("cityscapes-no-right");
    cityscapes_without_labels(&cs);
    let mut a = with_data(&cs, &[]);
    a.truncate(6);
    std::fs::remove_file(cs.join("rightImg8bit/val/aachen/aachen_000000_000019_rightImg8bit.png"))
        .unwrap();
    cases.push((
        "Cityscapes left without right".into(),
        a,
        vec!["rightImg8bit".into(), "no matching right image".into()],
    ));
    let k = tiny_kitti(&dir.join("good"), 2, 16, 32);
    for (extra, needles) in [
        (vec!["--limit", "0"], vec!["--limit 0", "nothing"]),
        (vec!["--limit=-1"], vec!["--limit", "-1"]),
        (vec!["--split", "everything"], vec!["--split", "everything"]),
        (vec!["--preset", "huge"], vec!["--preset", "huge"]),
    ] {
        cases.push((
            extra.join(" "),
            with_data(&k, &extra),
            needles.iter().map(|n| n.to_string()).collect(),
        ));
    }
    for (case, bad, needle) in bad_checkpoints(&dir, &ckpt, &k.join("image_2/000000_10.png")) {
        let mut a = with_data(&k, &[]);
        a[1] = s(&bad);
        cases.push((case, a, vec![s(&bad), needle.into()]));
    }
    for (out, needle) in [
        (s(&dir), "is a folder"),
        (s(&dir.join("nowhere/eval.json")), "does not exist"),
    ] {
        let mut a = with_data(&k, &[]);
        a[5] = out;
        cases.push((
            format!("--out {needle}"),
            a,
            vec!["--out".into(), needle.into()],
        ));
    }

    for (case, args, needles) in &cases {
        let o = run("eval", args);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        assert_refused(case, &o, &needles);
        assert_eq!(
            std::fs::read(&json).unwrap(),
            br#"{"earlier": "figures"}"#,
            "{case}: the earlier eval.json was overwritten"
        );
    }
    eprintln!("eval: {} bad inputs refused", cases.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn train_refuses_nonsense_flags_bad_data_and_bad_resumes() {
    let dir = temp_dir("train");
    let kitti = tiny_kitti(&dir.join("kit"), 5, 16, 32);
    let data = format!("kitti:{}", s(&kitti));
    let user_run = dir.join("earlier-run");
    let synth_dir = dir.join("synth");
    let common = |out: &Path| {
        vec![
            "--data".to_string(),
            data.clone(),
            "--synth-dir".into(),
            s(&synth_dir),
            "--crop".into(),
            "64x128".into(),
            "--checkpoint-every".into(),
            "1".into(),
            "--val-pairs".into(),
            "1".into(),
            "--out".into(),
            s(out),
            "--quiet".into(),
        ]
    };
    // `common` with the flags of `extra` in place of its own (clap takes
    // each flag once).
    let with = |out: &Path, extra: &[String]| {
        let name = |t: &str| t.split('=').next().unwrap().to_string();
        let given: Vec<String> = extra
            .iter()
            .filter(|t| t.starts_with("--"))
            .map(|t| name(t))
            .collect();
        let base = common(out);
        let mut a = Vec::new();
        let mut i = 0;
        while i < base.len() {
            let takes_value = base[i] != "--quiet";
            if !given.contains(&base[i]) {
                a.extend_from_slice(&base[i..i + 1 + usize::from(takes_value)]);
            }
            i += 1 + usize::from(takes_value);
        }
        let mut seen = Vec::new();
        // Within `extra` too, the last of a flag wins.
        let mut rest: Vec<Vec<String>> = Vec::new();
        let mut j = 0;
        while j < extra.len() {
            let t = &extra[j];
            let split = !t.contains('=') && j + 1 < extra.len() && !extra[j + 1].starts_with("--");
            let group = extra[j..j + 1 + usize::from(split)].to_vec();
            j += group.len();
            if let Some(k) = seen.iter().position(|n| *n == name(t)) {
                rest[k] = group;
            } else {
                seen.push(name(t));
                rest.push(group);
            }
        }
        a.extend(rest.into_iter().flatten());
        a
    };
    // The user's earlier run: 2 steps, a checkpoint after each.
    let mut a = common(&user_run);
    a.extend(["--steps".into(), "2".into()]);
    let o = run("train", &a);
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = user_run.join("checkpoints/step-0000002.safetensors");
    let before = snapshot(&user_run);

    let mut cases: Vec<(String, Vec<String>, Vec<String>)> = Vec::new();
    let mut case = |name: &str, extra: &[String], needles: &[&str]| {
        let a = with(&user_run, extra);
        cases.push((
            name.to_string(),
            a,
            needles.iter().map(|n| n.to_string()).collect(),
        ));
    };
    let flags: &[(&str, &[&str])] = &[
        ("--steps=-5", &["--steps", "-5"]),
        ("--steps=0", &["--steps 0", "nothing to train"]),
        ("--steps=ten", &["--steps", "ten"]),
        ("--lr=abc", &["--lr", "abc"]),
        ("--lr=0", &["--lr 0", "positive"]),
        ("--lr=-1", &["--lr -1", "positive"]),
        ("--lr=nan", &["--lr NaN", "positive"]),
        ("--lr=inf", &["--lr inf", "positive"]),
        ("--lr-halve-every=-3", &["--lr-halve-every", "-3"]),
        ("--crop=0x64", &["--crop 0x64", "positive"]),
        ("--crop=64x", &["--crop", "64x"]),
        ("--crop=64x-1", &["--crop", "64x-1"]),
        ("--crop=2x128", &["--crop 2x128", "3 pixels"]),
        ("--crop=64x64", &["--crop 64x64", "batch norm", "64x128"]),
        ("--crop=1x1", &["--crop 1x1", "3 pixels"]),
        (
            "--checkpoint-every=0",
            &["--checkpoint-every", "at least 1"],
        ),
        ("--validate-every=0", &["--validate-every", "at least 1"]),
        (
            "--keep-checkpoints=0",
            &["--keep-checkpoints", "at least 1"],
        ),
        ("--w-init=-1", &["--w-init -1", ">= 0"]),
        ("--w-seg=nan", &["--w-seg NaN", ">= 0"]),
        ("--w-ref-smoothness=-0.5", &["--w-ref-smoothness -0.5"]),
        ("--workers=-1", &["--workers", "-1"]),
        ("--seed=-1", &["--seed", "-1"]),
        ("--log-resources=x", &["--log-resources", "x"]),
        ("--data=kitti:", &["--data", "give the folder"]),
        ("--preset=huge", &["--preset", "huge"]),
    ];
    for (flag, needles) in flags {
        case(flag, &[flag.to_string()], needles);
    }
    let synth = |extra: &[&str]| {
        let mut v = vec!["--data".to_string(), "synthetic".into()];
        v.extend(extra.iter().map(|x| x.to_string()));
        v
    };
    case(
        "--synth-count 2",
        &synth(&["--synth-count", "2"]),
        &["--synth-count 2", "at least 5"],
    );
    case(
        "crop larger than the synthetic images",
        &synth(&["--synth-size", "32x32"]),
        &["--crop 64x128", "larger than the synthetic images"],
    );

    // Data folders: missing, not Cityscapes, a missing pair, a missing
    // ground-truth file (resuming the earlier run, so that the data are
    // what is checked).
    let resume = [
        "--resume".to_string(),
        s(&ckpt),
        "--steps".into(),
        "3".into(),
    ];
    let k = tiny_kitti(&dir.join("no-right"), 5, 16, 32);
    std::fs::remove_file(k.join("image_3/000002_10.png")).unwrap();
    let mut extra = resume.to_vec();
    extra.push(format!("--data=kitti:{}", s(&k)));
    case(
        "data folder with a left image without its right",
        &extra,
        &[
            &s(&k.join("image_3/000002_10.png")),
            "no matching right image",
        ],
    );
    let k = tiny_kitti(&dir.join("no-disp"), 5, 16, 32);
    std::fs::remove_file(k.join("disp_noc_0/000003_10.png")).unwrap();
    let mut extra = resume.to_vec();
    extra.push(format!("--data=kitti:{}", s(&k)));
    case(
        "data folder with a disparity file missing",
        &extra,
        &[&s(&k.join("disp_noc_0/000003_10.png")), "missing file"],
    );
    let mut extra = resume.to_vec();
    extra.push(format!("--data=cityscapes:{}", s(&kitti)));
    case(
        "a KITTI folder given as Cityscapes",
        &extra,
        &["--data cityscapes:", "not a Cityscapes root"],
    );
    let mut extra = resume.to_vec();
    extra.push(format!("--data=kitti:{}", s(&dir.join("nowhere"))));
    case(
        "missing data folder",
        &extra,
        &[&s(&dir.join("nowhere")), "missing folder"],
    );

    // Bad resumes.
    for (name, bad, needle) in bad_checkpoints(&dir, &ckpt, &kitti.join("image_2/000000_10.png")) {
        // Without metadata, another network's file is no training checkpoint.
        let needle = match needle {
            "tensors do not match" => "not a training checkpoint",
            n => n,
        };
        let extra = [
            "--resume".to_string(),
            s(&bad),
            "--steps".into(),
            "3".into(),
        ];
        case(&format!("--resume {name}"), &extra, &[&s(&bad), needle]);
    }
    let weights_only = dir.join("weights-only.safetensors");
    tiny_checkpoint(&weights_only);
    let extra = [
        "--resume".to_string(),
        s(&weights_only),
        "--steps".into(),
        "3".into(),
    ];
    case(
        "--resume a file without a training step",
        &extra,
        &[&s(&weights_only), "not a training checkpoint"],
    );
    let mut extra = resume.to_vec();
    extra.push("--preset=paper".into());
    case(
        "--resume a tiny checkpoint as paper",
        &extra,
        &[&s(&ckpt), "preset 'tiny'", "'paper'"],
    );
    let mut extra = resume.to_vec();
    extra.push("--no-refine".into());
    case(
        "--resume a checkpoint with refinement under --no-refine",
        &extra,
        &[&s(&ckpt), "tensors do not match", "refine."],
    );
    let mut extra = resume.to_vec();
    extra.push("--steps=1".into());
    case(
        "--resume a checkpoint past --steps",
        &extra,
        &[&s(&ckpt), "past --steps 1"],
    );
    case(
        "a fresh run into the folder of another run",
        &["--steps".to_string(), "3".into()],
        &[&s(&user_run), "already holds a run", "--resume"],
    );
    let file_out = dir.join("a-file");
    std::fs::write(&file_out, b"the user's file").unwrap();
    case(
        "--out is a file",
        &["--steps".into(), "1".into(), "--out".into(), s(&file_out)],
        &[&s(&file_out), "cannot create output folder"],
    );

    for (name, args, needles) in &cases {
        let o = run("train", args);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        assert_refused(name, &o, &needles);
        assert_unchanged(name, &user_run, &before);
    }
    assert_eq!(std::fs::read(&file_out).unwrap(), b"the user's file");
    eprintln!("train: {} bad inputs refused", cases.len());

    // A crop that is no multiple of 64 is padded, and trains.
    let a = with(
        &dir.join("odd-crop"),
        &["--steps", "1", "--crop", "65x100"].map(String::from),
    );
    let o = run("train", &a);
    assert!(o.status.success(), "65x100 crop: {}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn synth_refuses_bad_flags_and_keeps_an_existing_set() {
    let dir = temp_dir("synth");
    let kitti = tiny_kitti(&dir.join("existing"), 2, 16, 32);
    let before = snapshot(&kitti);
    let file = dir.join("a-file");
    std::fs::write(&file, b"keep").unwrap();
    let out = |p: &Path| vec!["--out".to_string(), s(p)];
    let mut cases: Vec<(&str, Vec<String>, Vec<String>)> = vec![
        (
            "--count 0",
            [out(&dir.join("new")), vec!["--count".into(), "0".into()]].concat(),
            vec!["--count 0".into()],
        ),
        (
            "--count abc",
            [out(&dir.join("new")), vec!["--count=abc".into()]].concat(),
            vec!["--count".into(), "abc".into()],
        ),
        (
            "--size 4x4",
            [out(&dir.join("new")), vec!["--size=4x4".into()]].concat(),
            vec!["--size".into(), "too small".into()],
        ),
        (
            "--max-disp 500",
            [out(&dir.join("new")), vec!["--max-disp=500".into()]].concat(),
            vec!["--max-disp".into(), "500".into()],
        ),
        (
            "--baseline -1",
            [out(&dir.join("new")), vec!["--baseline=-1".into()]].concat(),
            vec!["--baseline".into(), "positive".into()],
        ),
    ];
    cases.push((
        "--out holds a data set",
        out(&dir.join("existing")),
        vec![s(&dir.join("existing")), "already holds a data set".into()],
    ));
    cases.push((
        "--out is a file",
        out(&file),
        vec![s(&file), "Not a directory".into()],
    ));
    for (name, args, needles) in &cases {
        let o = run("synth", args);
        let needles: Vec<&str> = needles.iter().map(String::as_str).collect();
        assert_refused(name, &o, &needles);
        assert_unchanged(name, &kitti, &before);
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
    let _ = std::fs::remove_dir_all(&dir);
}

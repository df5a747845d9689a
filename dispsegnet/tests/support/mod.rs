//! Helpers of the program tests: scratch folders, running the programs,
//! the shape of a refusal, snapshots of the user's files, tiny data sets
//! and checkpoints. (Each test file uses a part of them.)
#![allow(dead_code)]

pub mod batch_norm;
pub mod gpu;
pub mod mutate;
pub mod resume;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dispsegnet::data::synth::{write_dataset, SynthConfig};
use dispsegnet::model::{DispSegNet, Preset};
use layers::checkpoint::Checkpoint;

/// The flags of a very small training run of `steps` steps into `out`:
/// five generated 64×128 pairs in `data`, 64×128 crops, a checkpoint and a
/// validation on one pair every `[checkpoint, validate]` steps, no
/// progress bar; then the flags a test varies, `more`.
pub fn small_train(
    out: &Path,
    data: &Path,
    steps: &str,
    [checkpoint, validate]: [&str; 2],
    more: &[&str],
) -> Vec<String> {
    let (out, data) = (out.to_str().unwrap(), data.to_str().unwrap());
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
        steps,
        "--checkpoint-every",
        checkpoint,
        "--validate-every",
        validate,
        "--val-pairs",
        "1",
        "--quiet",
    ];
    v.extend(more);
    v.into_iter().map(String::from).collect()
}

/// The KITTI-layout folder (holding `image_2`) of the set `small_train`
/// generated under `data`.
pub fn generated_kitti(data: &Path) -> PathBuf {
    let set = std::fs::read_dir(data)
        .unwrap()
        .next()
        .expect("a generated set")
        .unwrap()
        .path();
    set.join("training")
}

/// Assert that the checkpoint of a resumed run holds, bit for bit, the
/// tensors of the uninterrupted run's; returns them.
#[track_caller]
pub fn assert_resumed_equals_straight(straight: &Path, resumed: &Path) -> Vec<(String, Vec<f64>)> {
    let (a, b) = (checkpoint_tensors(straight), checkpoint_tensors(resumed));
    assert_eq!(
        a.len(),
        b.len(),
        "{}: another tensor count",
        resumed.display()
    );
    for ((na, va), (nb, vb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(
            va == vb,
            "{na} differs between the resumed and the uninterrupted run"
        );
    }
    a
}

/// An empty scratch folder for this test process.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dispsegnet-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn exe(bin: &str) -> &'static str {
    match bin {
        "train" => env!("CARGO_BIN_EXE_train"),
        "eval" => env!("CARGO_BIN_EXE_eval"),
        "infer" => env!("CARGO_BIN_EXE_infer"),
        "synth" => env!("CARGO_BIN_EXE_synth"),
        "ablation" => env!("CARGO_BIN_EXE_ablation"),
        "adapt" => env!("CARGO_BIN_EXE_adapt"),
        other => panic!("no binary {other}"),
    }
}

pub fn run<S: AsRef<std::ffi::OsStr>>(bin: &str, args: &[S]) -> Output {
    Command::new(exe(bin))
        .args(args)
        .output()
        .expect("the binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A refusal: non-zero exit, no panic, one line of message (clap's
/// "For more information" hint aside) holding every needle.
#[track_caller]
pub fn assert_refused(case: &str, o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert!(
        !o.status.success(),
        "{case}: expected a refusal, got success; stderr: {err}"
    );
    assert!(
        !err.contains("panicked"),
        "{case}: panic instead of an error: {err}"
    );
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with("For more information"))
        .collect();
    assert_eq!(lines.len(), 1, "{case}: not a one-line message: {err}");
    assert!(
        lines[0].starts_with("error: "),
        "{case}: message does not start with 'error: ': {err}"
    );
    // Shown with --nocapture: the table of cases and messages.
    eprintln!("[{case}] {}", lines[0]);
    for n in needles {
        assert!(
            lines[0].contains(n),
            "{case}: message does not mention '{n}': {err}"
        );
    }
}

/// Every file under `dir` with its bytes.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// `before` and the files under `dir` now are the same files, byte for byte.
#[track_caller]
pub fn assert_unchanged(case: &str, dir: &Path, before: &BTreeMap<PathBuf, Vec<u8>>) {
    let now = snapshot(dir);
    let names = |m: &BTreeMap<PathBuf, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(
        names(before),
        names(&now),
        "{case}: files under {} changed",
        dir.display()
    );
    for (p, bytes) in before {
        assert!(now[p] == *bytes, "{case}: {} was changed", p.display());
    }
}

/// A KITTI-layout folder (`<root>/training`) of `n` generated pairs of
/// `h × w`, with disparity and labels; returns the folder holding image_2.
pub fn tiny_kitti(root: &Path, n: usize, h: usize, w: usize) -> PathBuf {
    write_dataset(root, &SynthConfig::new(h, w), n, 0, &|| {}).unwrap()
}

/// A tiny-preset network's weights as `train` would name them (no
/// optimiser state): enough for `eval` and `infer`.
pub fn tiny_checkpoint(path: &Path) {
    let model = DispSegNet::preset(Preset::Tiny, 0);
    let mut meta = BTreeMap::new();
    meta.insert("preset".to_string(), "tiny".to_string());
    layers::checkpoint::save(path, &model, None, &meta).unwrap();
}

/// Every tensor of a checkpoint by name, in name order.
pub fn checkpoint_tensors(path: &Path) -> Vec<(String, Vec<f64>)> {
    let c = Checkpoint::read(path).unwrap();
    let mut names: Vec<String> = c.names().map(String::from).collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let t = c.tensor(&n).unwrap().to_vec_f64();
            (n, t)
        })
        .collect()
}

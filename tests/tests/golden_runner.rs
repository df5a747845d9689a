//! The golden runner must fail on folders that check less than the golden
//! README says: an op without a file, a `model_io` file without one of the
//! keys it must hold, an argument no runner reads, an argument that asks
//! for something the implementation does not do.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use integration_tests::golden::{golden_dir, run_folder};
use safetensors::SafeTensors;

/// A copy of the golden folder in a scratch folder of its own.
fn copy_of_golden(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("golden-runner-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(golden_dir()).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
    }
    dir
}

/// Rewrite a safetensors file: drop the tensors `drop`, and change its
/// metadata with `edit`.
fn rewrite(path: &Path, drop: &[&str], edit: impl Fn(&mut HashMap<String, String>)) {
    let bytes = std::fs::read(path).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut info = meta.metadata().clone().unwrap_or_default();
    edit(&mut info);
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let kept: Vec<_> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| !drop.contains(&n.as_str()))
        .collect();
    let out = safetensors::serialize(kept, Some(info)).unwrap();
    std::fs::write(path, out).unwrap();
}

fn failures_of(dir: &Path) -> String {
    let r = run_folder(dir);
    let _ = std::fs::remove_dir_all(dir);
    r.failures.join("\n")
}

#[test]
fn an_op_without_a_file_fails() {
    let dir = copy_of_golden("no-warp");
    for f in ["warp-left.safetensors", "warp-right.safetensors"] {
        std::fs::remove_file(dir.join(f)).unwrap();
    }
    let f = failures_of(&dir);
    assert!(f.contains("no golden file of op 'warp'"), "{f}");
}

#[test]
fn a_model_io_file_without_a_key_fails() {
    let dir = copy_of_golden("no-key");
    rewrite(
        &dir.join("tiny_model-io.safetensors"),
        &[
            "eval.embed_lo.left",
            "train.grad.refine.out.bias",
            "train32.grad.trunk.stem.conv.weight",
        ],
        |_| {},
    );
    let f = failures_of(&dir);
    assert!(
        f.contains("train32.grad.trunk.stem.conv.weight (missing from the file)"),
        "{f}"
    );
    assert!(
        f.contains("eval.embed_lo.left (missing from the file)"),
        "{f}"
    );
    assert!(
        f.contains("train.grad.refine.out.bias (missing from the file)"),
        "{f}"
    );
}

/// The float32 gradient rule reads its reference from the file: were
/// PyTorch's float32 pass exact (its gradients those of float64), the
/// tolerance falls to the README's 1e-3, which our float32 pass (worst
/// parameter about 5e-3 on the shipped file) cannot meet.
#[test]
fn the_f32_gradient_rule_follows_pytorchs_float32_error() {
    let dir = copy_of_golden("exact-torch32");
    let path = dir.join("tiny_model-io.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let info = meta.metadata().clone();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let tensors: Vec<_> = st
        .names()
        .into_iter()
        .map(|n| {
            let source = match n.strip_prefix("train32.") {
                Some(rest) => format!("train.{rest}"),
                None => n.to_string(),
            };
            (n.to_string(), st.tensor(&source).unwrap())
        })
        .collect();
    std::fs::write(&path, safetensors::serialize(tensors, info).unwrap()).unwrap();
    let f = failures_of(&dir);
    assert!(
        f.contains("tiny_model-io.safetensors [f32]") && f.contains("train.grad."),
        "{f}"
    );
    assert!(!f.contains("[f64]"), "{f}");
}

#[test]
fn arguments_are_honoured_or_refused() {
    let dir = copy_of_golden("args");
    let set_args = |file: &str, from: &str, to: &str| {
        rewrite(&dir.join(file), &[], |m| {
            let a = m.get_mut("args").unwrap();
            assert!(a.contains(from), "{a}");
            *a = a.replace(from, to);
        })
    };
    // An argument no runner reads, and a padding mode the warp lacks.
    set_args(
        "conv2d-0.safetensors",
        r#""op": "conv2d""#,
        r#""op": "conv2d", "groups": 2"#,
    );
    set_args(
        "warp-left.safetensors",
        r#""padding": "border""#,
        r#""padding": "zeros""#,
    );
    let f = failures_of(&dir);
    assert!(
        f.contains("conv2d-0.safetensors: argument 'groups' is not read"),
        "{f}"
    );
    assert!(
        f.contains("warp-left.safetensors [f64]: the case could not run") && f.contains("'zeros'"),
        "{f}"
    );
}

//! Checkpoints: bit-for-bit round trips, resumed training continuing
//! exactly, PyTorch state dicts, and every kind of bad file giving an error
//! that names the file and the tensor.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use autograd::Var;
use layers::checkpoint::{self, Checkpoint, CheckpointError};
use layers::{impl_module, Adam, BatchNorm2d, Conv2d, Module, StepLr};
use safetensors::tensor::TensorView;
use safetensors::Dtype;
use tensor::{DType, Rng, Tensor};

/// A fresh folder for one test.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("layers-ckpt-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

struct Cb {
    conv: Conv2d,
    bn: BatchNorm2d,
}
impl_module!(Cb { conv, bn });

struct Toy {
    stem: Cb,
    head: Conv2d,
}
impl_module!(Toy { stem, head });

fn toy(seed: u64) -> Toy {
    let mut rng = Rng::new(seed);
    Toy {
        stem: Cb {
            conv: Conv2d::new(3, 4, 3, 1, 1, 1, false, &mut rng),
            bn: BatchNorm2d::new(4),
        },
        head: Conv2d::new(4, 2, 3, 2, 1, 1, true, &mut rng),
    }
}

/// One training step on a fixed batch: conv → batch-norm (training mode,
/// so the running statistics change too) → leaky ReLU → conv.
fn train_step(m: &Toy, opt: &mut Adam, x: &Tensor, target: &Tensor) {
    opt.zero_grad();
    let h = m
        .stem
        .bn
        .forward(&m.stem.conv.forward(&Var::constant(x.clone())));
    let y = m.head.forward(&h.leaky_relu(0.2));
    let d = y.sub(&Var::constant(target.clone()));
    d.mul(&d).mean_all().backward().unwrap();
    opt.step();
}

fn batch() -> (Tensor, Tensor) {
    let mut rng = Rng::new(99);
    (
        Tensor::randn(&[2, 3, 5, 4], 0.0, 1.0, DType::F32, &mut rng),
        Tensor::randn(&[2, 2, 3, 2], 0.0, 1.0, DType::F32, &mut rng),
    )
}

fn optimizer(m: &Toy) -> Adam {
    Adam::new(m.named_params(), 0.05).with_schedule(StepLr {
        every: 4,
        factor: 0.5,
    })
}

/// Every tensor's bits.
fn bits(m: &dyn Module) -> BTreeMap<String, Vec<u64>> {
    m.state_dict()
        .into_iter()
        .map(|(n, t)| (n, t.to_vec_f64().iter().map(|v| v.to_bits()).collect()))
        .collect()
}

/// The same names with the same bits, naming the first tensor that differs.
fn assert_same_bits(a: &dyn Module, b: &dyn Module) {
    let (a, b) = (bits(a), bits(b));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, va) in &a {
        assert!(va == &b[name], "tensor {name} differs");
    }
}

#[test]
fn module_state_round_trips_bit_for_bit() {
    let dir = scratch("round-trip");
    let path = dir.join("m.safetensors");
    let a = toy(1);
    a.stem
        .bn
        .running_var
        .set(Tensor::from_vec(vec![0.5f32, 1.5, 2.5, 1e-30], &[4]));
    let mut meta = BTreeMap::new();
    meta.insert("preset".to_string(), "tiny".to_string());
    meta.insert("config".to_string(), r#"{"width": 8}"#.to_string());
    checkpoint::save(&path, &a, None, &meta).unwrap();

    let b = toy(2);
    assert_ne!(bits(&a), bits(&b));
    let got_meta = checkpoint::load(&path, &b, None).unwrap();
    assert_same_bits(&a, &b);
    assert_eq!(got_meta, meta);
    for (_, t) in b.state_dict() {
        assert_eq!(t.dtype(), DType::F32);
    }
    // The write left no temporary file behind.
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(files, ["m.safetensors"]);

    // f64 modules save and load as f64, bit for bit.
    a.to_dtype(DType::F64);
    checkpoint::save(&path, &a, None, &BTreeMap::new()).unwrap();
    let c = toy(3);
    c.to_dtype(DType::F64);
    checkpoint::load(&path, &c, None).unwrap();
    assert_same_bits(&a, &c);
    assert_eq!(
        Checkpoint::read(&path)
            .unwrap()
            .tensor("head.bias")
            .unwrap()
            .dtype(),
        DType::F64
    );
}

#[test]
fn resumed_training_is_bit_identical() {
    let dir = scratch("resume");
    let path = dir.join("step3.safetensors");
    let (x, target) = batch();
    let (k, total) = (3, 9);

    // Uninterrupted, with the stem frozen for the first two steps so that
    // per-parameter step counts differ.
    let a = toy(5);
    let mut opt_a = optimizer(&a);
    opt_a.freeze("stem");
    for s in 0..total {
        if s == 2 {
            opt_a.unfreeze("stem");
        }
        train_step(&a, &mut opt_a, &x, &target);
    }

    // Interrupted after k steps.
    let b = toy(5);
    let mut opt_b = optimizer(&b);
    opt_b.freeze("stem");
    for s in 0..k {
        if s == 2 {
            opt_b.unfreeze("stem");
        }
        train_step(&b, &mut opt_b, &x, &target);
    }
    let mut meta = BTreeMap::new();
    meta.insert("step".to_string(), k.to_string());
    checkpoint::save(&path, &b, Some(&opt_b), &meta).unwrap();

    let c = toy(6);
    let mut opt_c = optimizer(&c);
    let got = checkpoint::load(&path, &c, Some(&mut opt_c)).unwrap();
    assert_eq!(
        got, meta,
        "the optimiser's keys stay out of the user's metadata"
    );
    assert_eq!(opt_c.steps(), k as u64);
    assert_eq!(opt_c.lr(), opt_b.lr());
    for _ in k..total {
        train_step(&c, &mut opt_c, &x, &target);
    }
    assert_same_bits(&a, &c);
    assert!(
        c.stem
            .bn
            .running_mean
            .get()
            .to_vec_f64()
            .iter()
            .all(|&v| v != 0.0),
        "training mode updates the running statistics"
    );
    assert_eq!(opt_a.state()["stem.conv.weight"].step, (total - 2) as u64);
    assert_eq!(opt_c.state()["stem.conv.weight"].step, (total - 2) as u64);
    for (name, st) in opt_a.state() {
        let sc = &opt_c.state()[name];
        assert_eq!(st.m.to_vec_f64(), sc.m.to_vec_f64(), "{name}");
        assert_eq!(st.v.to_vec_f64(), sc.v.to_vec_f64(), "{name}");
    }
}

/// A safetensors file of the given tensors (values as f64, stored as `dtype`).
fn write_file(path: &Path, tensors: &[(&str, Dtype, Vec<usize>, Vec<f64>)]) {
    let raw: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, dt, shape, v)| {
            let bytes: Vec<u8> = match dt {
                Dtype::F32 => v.iter().flat_map(|x| (*x as f32).to_le_bytes()).collect(),
                Dtype::F64 => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                Dtype::I64 => v.iter().flat_map(|x| (*x as i64).to_le_bytes()).collect(),
                Dtype::I32 => v.iter().flat_map(|x| (*x as i32).to_le_bytes()).collect(),
                other => panic!("write_file: {other:?}"),
            };
            (n.to_string(), *dt, shape.clone(), bytes)
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = raw
        .iter()
        .map(|(n, dt, s, b)| (n.clone(), TensorView::new(*dt, s.clone(), b).unwrap()))
        .collect();
    std::fs::write(path, safetensors::serialize(views, None).unwrap()).unwrap();
}

/// The toy's state as (name, F64, shape, values) rows, PyTorch style.
fn rows(m: &dyn Module) -> Vec<(String, Dtype, Vec<usize>, Vec<f64>)> {
    m.state_dict()
        .into_iter()
        .map(|(n, t)| (n, Dtype::F64, t.shape().to_vec(), t.to_vec_f64()))
        .collect()
}

fn write_rows(path: &Path, rows: &[(String, Dtype, Vec<usize>, Vec<f64>)]) {
    let borrowed: Vec<(&str, Dtype, Vec<usize>, Vec<f64>)> = rows
        .iter()
        .map(|(n, d, s, v)| (n.as_str(), *d, s.clone(), v.clone()))
        .collect();
    write_file(path, &borrowed);
}

#[test]
fn loads_a_pytorch_state_dict_in_f64_with_num_batches_tracked() {
    let dir = scratch("pytorch");
    let path = dir.join("torch.safetensors");
    let src = toy(10);
    let mut r = rows(&src);
    r.push((
        "stem.bn.num_batches_tracked".into(),
        Dtype::I64,
        vec![],
        vec![7.0],
    ));
    write_rows(&path, &r);
    let m = toy(11);
    checkpoint::load(&path, &m, None).unwrap();
    for (name, t) in m.state_dict() {
        assert_eq!(t.dtype(), DType::F32, "{name} keeps the module's type");
        assert_eq!(
            t.to_vec_f64(),
            src.state_dict()[&name].to_vec_f64(),
            "{name}"
        );
    }
}

/// Load `path` into a fresh toy; the error's message, checking that the
/// module was left as it was.
fn load_error(path: &Path) -> (CheckpointError, String) {
    let m = toy(20);
    let before = bits(&m);
    let err = checkpoint::load(path, &m, None).expect_err("the load should fail");
    assert_eq!(bits(&m), before, "a failed load changed the module");
    let msg = err.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "message names no file: {msg}"
    );
    (err, msg)
}

#[test]
fn truncated_file() {
    let dir = scratch("truncated");
    let path = dir.join("t.safetensors");
    checkpoint::save(&path, &toy(1), None, &BTreeMap::new()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for cut in [bytes.len() - 1, bytes.len() / 2, 9, 3, 0] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let (err, msg) = load_error(&path);
        assert!(
            matches!(err, CheckpointError::Corrupt { .. }),
            "cut at {cut}: {msg}"
        );
    }
}

#[test]
fn random_bytes() {
    let dir = scratch("random");
    let path = dir.join("r.safetensors");
    let mut rng = Rng::new(3);
    for len in [16, 1000, 100_000] {
        let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
        std::fs::write(&path, &bytes).unwrap();
        let (err, msg) = load_error(&path);
        assert!(matches!(err, CheckpointError::Corrupt { .. }), "{msg}");
    }
    // A plausible header length followed by garbage JSON.
    let mut bytes = 20u64.to_le_bytes().to_vec();
    bytes.extend(b"{\"a\": [1, 2, 3, 4, 5]}");
    std::fs::write(&path, &bytes).unwrap();
    let (err, msg) = load_error(&path);
    assert!(matches!(err, CheckpointError::Corrupt { .. }), "{msg}");
}

#[test]
fn missing_file() {
    let path = scratch("absent").join("none.safetensors");
    let (err, _) = load_error(&path);
    assert!(matches!(err, CheckpointError::Read { .. }));
}

#[test]
fn wrong_dtype() {
    let dir = scratch("dtype");
    let path = dir.join("d.safetensors");
    let mut r = rows(&toy(1));
    let i = r.iter().position(|x| x.0 == "head.bias").unwrap();
    r[i].1 = Dtype::I32;
    write_rows(&path, &r);
    let (err, msg) = load_error(&path);
    let CheckpointError::Mismatch(mm) = err else {
        panic!("{msg}")
    };
    assert_eq!(
        mm.wrong_dtype,
        [("head.bias".to_string(), "I32".to_string())]
    );
    assert!(msg.contains("head.bias") && msg.contains("I32"), "{msg}");
}

#[test]
fn missing_tensor() {
    let dir = scratch("missing");
    let path = dir.join("m.safetensors");
    let r: Vec<_> = rows(&toy(1))
        .into_iter()
        .filter(|x| x.0 != "stem.bn.running_var")
        .collect();
    write_rows(&path, &r);
    let (err, msg) = load_error(&path);
    let CheckpointError::Mismatch(mm) = err else {
        panic!("{msg}")
    };
    assert_eq!(mm.missing, ["stem.bn.running_var"]);
    assert!(mm.unexpected.is_empty() && mm.wrong_shape.is_empty());
    assert!(msg.contains("stem.bn.running_var"), "{msg}");

    // Not strict: the rest loads.
    let m = toy(20);
    Checkpoint::read(&path)
        .unwrap()
        .load_module(&m, false)
        .unwrap();
    assert_eq!(bits(&m)["head.weight"], bits(&toy(1))["head.weight"]);
}

#[test]
fn extra_tensor() {
    let dir = scratch("extra");
    let path = dir.join("e.safetensors");
    let mut r = rows(&toy(1));
    r.push(("head.scale".into(), Dtype::F32, vec![2], vec![1.0, 2.0]));
    write_rows(&path, &r);
    let (err, msg) = load_error(&path);
    let CheckpointError::Mismatch(mm) = err else {
        panic!("{msg}")
    };
    assert_eq!(mm.unexpected, ["head.scale"]);
    assert!(msg.contains("head.scale"), "{msg}");
}

#[test]
fn wrong_shape() {
    let dir = scratch("shape");
    let path = dir.join("s.safetensors");
    let mut r = rows(&toy(1));
    let i = r.iter().position(|x| x.0 == "stem.conv.weight").unwrap();
    r[i].2 = vec![4, 27];
    write_rows(&path, &r);
    let (err, msg) = load_error(&path);
    let CheckpointError::Mismatch(mm) = err else {
        panic!("{msg}")
    };
    assert_eq!(mm.wrong_shape.len(), 1);
    assert_eq!(mm.wrong_shape[0].name, "stem.conv.weight");
    assert_eq!(mm.wrong_shape[0].in_file, [4, 27]);
    assert_eq!(mm.wrong_shape[0].expected, [4, 3, 3, 3]);
    assert!(
        msg.contains("stem.conv.weight") && msg.contains("[4, 3, 3, 3]"),
        "{msg}"
    );
}

#[test]
fn every_problem_is_reported_in_one_error() {
    let dir = scratch("all");
    let path = dir.join("a.safetensors");
    let mut r: Vec<_> = rows(&toy(1))
        .into_iter()
        .filter(|x| x.0 != "head.bias")
        .collect();
    r.push(("extra.weight".into(), Dtype::F64, vec![1], vec![0.0]));
    let i = r.iter().position(|x| x.0 == "stem.bn.weight").unwrap();
    r[i].2 = vec![2, 2];
    let i = r.iter().position(|x| x.0 == "stem.bn.bias").unwrap();
    r[i].1 = Dtype::I64;
    write_rows(&path, &r);
    let (err, msg) = load_error(&path);
    let CheckpointError::Mismatch(mm) = err else {
        panic!("{msg}")
    };
    assert_eq!(mm.missing, ["head.bias"]);
    assert_eq!(mm.unexpected, ["extra.weight"]);
    assert_eq!(mm.wrong_shape[0].name, "stem.bn.weight");
    assert_eq!(mm.wrong_dtype[0].0, "stem.bn.bias");
    for name in [
        "head.bias",
        "extra.weight",
        "stem.bn.weight",
        "stem.bn.bias",
    ] {
        assert!(msg.contains(name), "{name} not in: {msg}");
    }
}

#[test]
fn bad_optimizer_state() {
    let dir = scratch("optim");
    let path = dir.join("o.safetensors");
    let (x, target) = batch();
    let m = toy(1);
    let mut opt = optimizer(&m);
    train_step(&m, &mut opt, &x, &target);

    // A model-only checkpoint has no optimiser state to load.
    checkpoint::save(&path, &m, None, &BTreeMap::new()).unwrap();
    let err = checkpoint::load(&path, &toy(2), Some(&mut optimizer(&m))).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, CheckpointError::Metadata { .. }) && msg.contains("adam.step"),
        "{msg}"
    );
    assert!(msg.contains(&path.display().to_string()), "{msg}");

    // An optimiser over fewer parameters finds moments it does not know.
    checkpoint::save(&path, &m, Some(&opt), &BTreeMap::new()).unwrap();
    let fresh = toy(2);
    let mut partial = Adam::new(
        fresh
            .named_params()
            .into_iter()
            .filter(|(n, _)| n != "head.bias")
            .collect(),
        0.05,
    );
    let err = checkpoint::load(&path, &fresh, Some(&mut partial)).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("adam.m.head.bias") && msg.contains("adam.v.head.bias"),
        "{msg}"
    );
    assert_eq!(partial.steps(), 0, "a failed load changed the optimiser");

    // User metadata may not use the optimiser's keys.
    let mut meta = BTreeMap::new();
    meta.insert("adam.step".to_string(), "1".to_string());
    let err = checkpoint::save(&path, &m, None, &meta).unwrap_err();
    assert!(err.to_string().contains("adam.step"));
}

#[test]
fn save_fails_cleanly_into_a_missing_folder() {
    let path = scratch("nofolder").join("absent").join("x.safetensors");
    let err = checkpoint::save(&path, &toy(1), None, &BTreeMap::new()).unwrap_err();
    assert!(matches!(err, CheckpointError::Write(_)), "{err}");
    assert!(err.to_string().contains(&path.display().to_string()));
}

#[test]
fn saving_over_a_checkpoint_replaces_it_whole() {
    let dir = scratch("replace");
    let path = dir.join("c.safetensors");
    checkpoint::save(&path, &toy(1), None, &BTreeMap::new()).unwrap();
    let b = toy(2);
    checkpoint::save(&path, &b, None, &BTreeMap::new()).unwrap();
    let c = toy(3);
    checkpoint::load(&path, &c, None).unwrap();
    assert_same_bits(&b, &c);
}

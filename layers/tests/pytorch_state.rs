//! The loader on a file PyTorch wrote: the golden `tiny_model-weights`
//! state dict (float64), strictly loaded into a module whose tensors are
//! those of `params-tiny.txt`, in f32.

use std::path::PathBuf;

use autograd::Var;
use layers::checkpoint::Checkpoint;
use layers::{Buffer, Module};
use tensor::{DType, Tensor};

/// A module made of a list of named tensors (running statistics as buffers).
struct Listed {
    params: Vec<(String, Var)>,
    buffers: Vec<(String, Buffer)>,
}

impl Module for Listed {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        for (n, p) in &self.params {
            f(&layers::join(prefix, n), p);
        }
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        for (n, b) in &self.buffers {
            f(&layers::join(prefix, n), b);
        }
    }
    fn set_training(&self, _training: bool) {}
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The golden folder: `$GOLDEN_DIR`, else the repository's copy.
fn golden_dir() -> PathBuf {
    std::env::var_os("GOLDEN_DIR").map_or_else(|| repo().join("tests/golden"), PathBuf::from)
}

fn tiny_list() -> Listed {
    let text = std::fs::read_to_string(repo().join("tests/spec/params-tiny.txt")).unwrap();
    let mut m = Listed {
        params: Vec::new(),
        buffers: Vec::new(),
    };
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let (name, shape) = line.split_once(' ').unwrap();
        let shape: Vec<usize> = shape
            .trim_matches(|c| c == '[' || c == ']')
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|s| s.trim().parse().unwrap())
            .collect();
        let t = Tensor::zeros(&shape, DType::F32);
        if name.ends_with("running_mean") || name.ends_with("running_var") {
            m.buffers.push((name.to_string(), Buffer::new(t)));
        } else {
            m.params.push((name.to_string(), Var::param(t)));
        }
    }
    m
}

#[test]
fn loads_the_golden_pytorch_state_dict() {
    let path = golden_dir().join("tiny_model-weights.safetensors");
    let ckpt = Checkpoint::read(&path).unwrap();
    assert_eq!(
        ckpt.metadata()["args"],
        r#"{"op": "model_weights", "preset": "tiny"}"#
    );
    let m = tiny_list();
    assert_eq!(
        m.num_params(),
        304_109,
        "SPEC §6's count of trainable values"
    );
    ckpt.load_module(&m, true).unwrap();
    for (name, t) in m.state_dict() {
        assert_eq!(t.dtype(), DType::F32, "{name}");
        let want: Vec<f64> = ckpt
            .tensor(&name)
            .unwrap()
            .to_vec_f64()
            .iter()
            .map(|&v| v as f32 as f64)
            .collect();
        assert_eq!(t.to_vec_f64(), want, "{name}");
    }
    // Running variances are positive in any trained or fresh state dict.
    let (_, rv) = &m.buffers[m
        .buffers
        .iter()
        .position(|(n, _)| n.ends_with("running_var"))
        .unwrap()];
    assert!(rv.get().to_vec_f64().iter().all(|&v| v > 0.0));
}

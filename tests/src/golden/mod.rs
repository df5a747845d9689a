//! Golden cases: PyTorch float64 results (see tests/golden/README.md).
//! `run_case` dispatches a case to the runner of its op family; each
//! family's runner lives in its own file beside this one.

use std::cell::RefCell;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};
use serde_json::Value;
use tensor::{DType, Tensor};

mod basic;
mod conv;
mod folder;
mod kernels;
mod model;
mod optim;

pub use folder::{run_folder, FolderReport, GOLDEN_OPS};

/// One golden file: its op, its arguments and every tensor in it (as f64).
/// The arguments are read through the `arg_*` methods, which note each
/// one read, so that an argument no runner honours is found
/// ([`Case::unread_args`]).
pub struct Case {
    pub path: PathBuf,
    pub op: String,
    args: Value,
    pub tensors: HashMap<String, Tensor>,
    read: RefCell<BTreeSet<String>>,
}

impl Case {
    fn arg(&self, key: &str) -> &Value {
        self.read.borrow_mut().insert(key.to_string());
        &self.args[key]
    }

    /// The arguments of the file that the runner did not read (`op` aside):
    /// an argument the implementation does not honour.
    pub fn unread_args(&self) -> Vec<String> {
        let read = self.read.borrow();
        match &self.args {
            Value::Object(m) => m
                .keys()
                .filter(|k| *k != "op" && !read.contains(*k))
                .cloned()
                .collect(),
            _ => Vec::new(),
        }
    }

    /// A string argument.
    pub fn arg_str(&self, key: &str) -> &str {
        self.arg(key).as_str().unwrap_or_else(|| {
            panic!(
                "{}: argument '{key}' missing or not a string",
                self.path.display()
            )
        })
    }
    /// A tensor of the case, converted to `dtype`.
    pub fn get(&self, name: &str, dtype: DType) -> Tensor {
        self.tensors
            .get(name)
            .unwrap_or_else(|| panic!("{}: no tensor '{name}'", self.path.display()))
            .to_dtype(dtype)
    }

    pub fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    pub fn arg_f64(&self, key: &str) -> f64 {
        self.arg(key).as_f64().unwrap_or_else(|| {
            panic!(
                "{}: argument '{key}' missing or not a number",
                self.path.display()
            )
        })
    }

    pub fn arg_usize(&self, key: &str) -> usize {
        self.arg_f64(key) as usize
    }

    /// A flag; absent means false.
    pub fn arg_bool(&self, key: &str) -> bool {
        self.arg(key).as_bool().unwrap_or(false)
    }

    /// An argument given as a number or a list of numbers, as a list.
    pub fn arg_list(&self, key: &str) -> Vec<usize> {
        match self.arg(key) {
            Value::Array(a) => a
                .iter()
                .map(|v| v.as_f64().unwrap_or(0.0) as usize)
                .collect(),
            v => vec![v
                .as_f64()
                .unwrap_or_else(|| panic!("{}: argument '{key}' missing", self.path.display()))
                as usize],
        }
    }
}

/// The folder of golden files: `$GOLDEN_DIR`, else the copy in tests/golden.
pub fn golden_dir() -> PathBuf {
    match std::env::var_os("GOLDEN_DIR") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("golden"),
    }
}

/// Every `*.safetensors` file of a golden folder, sorted.
pub fn case_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot read golden folder {}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    files
}

fn decode(view: &safetensors::tensor::TensorView<'_>, path: &Path, name: &str) -> Tensor {
    let bytes = view.data();
    let values: Vec<f64> = match view.dtype() {
        Dtype::F64 => bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect(),
        Dtype::F32 => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        Dtype::I64 => bytes
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        other => panic!(
            "{}: tensor '{name}' has unsupported dtype {other:?}",
            path.display()
        ),
    };
    Tensor::from_vec(values, view.shape())
}

pub fn load_case(path: &Path) -> Case {
    let bytes =
        std::fs::read(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let (_, meta) =
        SafeTensors::read_metadata(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let args: Value = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("args"))
        .map(|s| {
            serde_json::from_str(s)
                .unwrap_or_else(|e| panic!("{}: bad args JSON: {e}", path.display()))
        })
        .unwrap_or(Value::Null);
    let st = SafeTensors::deserialize(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let tensors = st
        .tensors()
        .iter()
        .map(|(n, v)| (n.clone(), decode(v, path, n)))
        .collect();
    Case {
        path: path.to_path_buf(),
        op: args["op"].as_str().unwrap_or("").to_string(),
        args,
        tensors,
        read: RefCell::new(BTreeSet::new()),
    }
}

/// ‖a − b‖ / ‖b‖ (‖a‖ where ‖b‖ = 0), over the whole tensor.
pub fn rel_err(got: &Tensor, want: &Tensor) -> f64 {
    assert_eq!(
        got.shape(),
        want.shape(),
        "shape {:?}, expected {:?}",
        got.shape(),
        want.shape()
    );
    let (a, b) = (got.to_vec_f64(), want.to_vec_f64());
    let diff: f64 = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = b.iter().map(|y| y * y).sum::<f64>().sqrt();
    if norm == 0.0 {
        diff
    } else {
        diff / norm
    }
}

/// Tolerances of one element type: outputs and gradients.
#[derive(Copy, Clone, Debug)]
pub struct Tolerance {
    pub output: f64,
    pub grad: f64,
}

/// The foundation issue's tolerances for single ops (the golden README's
/// figures): f64 1e-10; f32 1e-5 on outputs, 1e-4 on gradients.
pub fn op_tolerance(dtype: DType) -> Tolerance {
    match dtype {
        DType::F64 => Tolerance {
            output: 1e-10,
            grad: 1e-10,
        },
        DType::F32 => Tolerance {
            output: 1e-5,
            grad: 1e-4,
        },
    }
}

/// The kernel issue's tolerances (convolutions, pooling, sampling):
/// f64 1e-9; f32 1e-4 on outputs, 1e-3 on gradients.
pub fn kernel_tolerance(dtype: DType) -> Tolerance {
    match dtype {
        DType::F64 => Tolerance {
            output: 1e-9,
            grad: 1e-9,
        },
        DType::F32 => Tolerance {
            output: 1e-4,
            grad: 1e-3,
        },
    }
}

/// The outcome of one comparison.
#[derive(Clone, Debug)]
pub struct Check {
    pub name: String,
    pub err: f64,
    pub tol: f64,
}

impl Check {
    pub fn passed(&self) -> bool {
        self.err <= self.tol
    }
}

pub fn check(name: &str, got: &Tensor, want: &Tensor, tol: f64) -> Check {
    Check {
        name: name.to_string(),
        err: rel_err(got, want),
        tol,
    }
}

/// What running a case gave.
pub enum Outcome {
    /// Comparisons made (each may pass or fail).
    Ran(Vec<Check>),
    /// The file is data for another case (e.g. model weights).
    Data,
    /// No runner knows this op yet.
    Unknown,
}

/// Run one case in one element type.
pub fn run_case(case: &Case, dtype: DType) -> Outcome {
    match case.op.as_str() {
        "softmax" | "log_softmax" | "leaky_relu" | "cross_entropy" => {
            Outcome::Ran(basic::run(case, dtype))
        }
        "adam" => Outcome::Ran(optim::run(case, dtype)),
        "conv2d" | "conv3d" | "conv_transpose3d" => Outcome::Ran(conv::run(case, dtype)),
        "batch_norm" | "max_pool2d" | "avg_pool2d" | "avg_pool2d_ceil" | "bilinear"
        | "trilinear" | "warp" | "cost_volume" => Outcome::Ran(kernels::run(case, dtype)),
        "soft_argmin" | "ssim_dist" | "total_loss" | "model_weights" | "model_io" => {
            model::run(case, dtype)
        }
        _ => Outcome::Unknown,
    }
}

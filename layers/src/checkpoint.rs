//! safetensors checkpoints: a module's parameters and buffers under their
//! dotted names, optionally Adam's state (`adam.m.<name>`, `adam.v.<name>`,
//! step counts in the metadata), and the user's metadata.
//!
//! Loading accepts what PyTorch's `safetensors.torch.save_file(model.state_dict())`
//! writes: f32 or f64 tensors (cast to the module's type), `num_batches_tracked`
//! entries ignored. It is strict by default: every missing, unexpected,
//! wrongly shaped or wrongly typed tensor is reported together in one error.
//! Saving goes through [`write_atomic`](crate::write_atomic) (a temporary
//! file beside the target, synced, renamed over it), so an interrupted save
//! never leaves a broken checkpoint.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

use autograd::Var;
use safetensors::{Dtype, SafeTensors, View};
use tensor::{CpuStorage, Tensor};

use crate::atomic_file::write_atomic;
use crate::module::{Buffer, Module};
use crate::optim::{Adam, AdamState};

/// Metadata key of the optimiser's step count.
pub const ADAM_STEP_KEY: &str = "adam.step";
/// Metadata key of each parameter's own step count (a JSON object).
pub const ADAM_PARAM_STEPS_KEY: &str = "adam.param_steps";
/// Metadata key of the optimiser's settings (JSON; informative).
pub const ADAM_CONFIG_KEY: &str = "adam.config";
const ADAM_PREFIX: &str = "adam.";
const ADAM_M: &str = "adam.m.";
const ADAM_V: &str = "adam.v.";

/// A tensor whose shape differs between the file and the module.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WrongShape {
    pub name: String,
    pub in_file: Vec<usize>,
    pub expected: Vec<usize>,
}

/// Everything that keeps a file's tensors from fitting a module (or an
/// optimiser), found in one pass.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Mismatch {
    pub path: PathBuf,
    pub missing: Vec<String>,
    pub unexpected: Vec<String>,
    pub wrong_shape: Vec<WrongShape>,
    /// Tensors stored in a type other than F32/F64: (name, type).
    pub wrong_dtype: Vec<(String, String)>,
}

impl Mismatch {
    fn new(path: &Path) -> Mismatch {
        Mismatch {
            path: path.to_path_buf(),
            ..Mismatch::default()
        }
    }

    fn is_empty(&self) -> bool {
        self.missing.is_empty()
            && self.unexpected.is_empty()
            && self.wrong_shape.is_empty()
            && self.wrong_dtype.is_empty()
    }

    fn into_result(self) -> Result<(), CheckpointError> {
        if self.is_empty() {
            Ok(())
        } else {
            Err(CheckpointError::Mismatch(self))
        }
    }
}

/// At most this many names of each kind in a message, then how many more.
const NAMES_SHOWN: usize = 10;

fn name_list(items: &[String]) -> String {
    let mut s = items[..items.len().min(NAMES_SHOWN)].join(", ");
    if items.len() > NAMES_SHOWN {
        s.push_str(&format!(" and {} more", items.len() - NAMES_SHOWN));
    }
    s
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: tensors do not match", self.path.display())?;
        if !self.missing.is_empty() {
            write!(f, "; missing from the file: {}", name_list(&self.missing))?;
        }
        if !self.unexpected.is_empty() {
            write!(
                f,
                "; unexpected in the file: {}",
                name_list(&self.unexpected)
            )?;
        }
        if !self.wrong_shape.is_empty() {
            let items: Vec<String> = self
                .wrong_shape
                .iter()
                .map(|w| {
                    format!(
                        "{} ({:?} in the file, {:?} expected)",
                        w.name, w.in_file, w.expected
                    )
                })
                .collect();
            write!(f, "; wrong shape: {}", name_list(&items))?;
        }
        if !self.wrong_dtype.is_empty() {
            let items: Vec<String> = self
                .wrong_dtype
                .iter()
                .map(|(n, d)| format!("{n} ({d}; only F32 and F64 load)"))
                .collect();
            write!(f, "; wrong dtype: {}", name_list(&items))?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    // The I/O error is in the message, not a `source`, so that a chain
    // printed with `{:#}` does not say it twice.
    #[error("{}: cannot read: {error}", path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The file system refused the save (from `write_atomic`: the message
    /// names the file and the stage that failed).
    #[error("{0}")]
    Write(std::io::Error),
    #[error("{}: cannot serialise the tensors: {reason}", path.display())]
    Serialize { path: PathBuf, reason: String },
    #[error("{}: not a valid safetensors file: {reason}", path.display())]
    Corrupt { path: PathBuf, reason: String },
    #[error("{}: metadata '{key}': {reason}", path.display())]
    Metadata {
        path: PathBuf,
        key: String,
        reason: String,
    },
    #[error("{}: tensor name '{name}' occurs twice in the module", path.display())]
    DuplicateName { path: PathBuf, name: String },
    #[error("{0}")]
    Mismatch(Mismatch),
}

/// A tensor as read from a file: loadable, or of a type we do not load.
#[derive(Clone, Debug)]
enum Entry {
    Tensor(Tensor),
    Unsupported { dtype: String, shape: Vec<usize> },
}

impl Entry {
    fn shape(&self) -> &[usize] {
        match self {
            Entry::Tensor(t) => t.shape(),
            Entry::Unsupported { shape, .. } => shape,
        }
    }
}

/// Where a module's tensor goes when loaded.
enum Target {
    Param(Var),
    Buffer(Buffer),
}

impl Target {
    fn value(&self) -> Tensor {
        match self {
            Target::Param(p) => p.value(),
            Target::Buffer(b) => b.get(),
        }
    }
}

/// Names PyTorch writes that we have no use for.
fn ignored(name: &str) -> bool {
    name == "num_batches_tracked" || name.ends_with(".num_batches_tracked")
}

/// A checkpoint read into memory.
pub struct Checkpoint {
    path: PathBuf,
    tensors: BTreeMap<String, Entry>,
    metadata: BTreeMap<String, String>,
}

impl Checkpoint {
    /// Read and validate a safetensors file.
    pub fn read(path: impl AsRef<Path>) -> Result<Checkpoint, CheckpointError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|error| CheckpointError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Checkpoint::from_bytes(path, &bytes)
    }

    /// Validate the bytes of a safetensors file; `path` names it in errors.
    pub fn from_bytes(path: impl AsRef<Path>, bytes: &[u8]) -> Result<Checkpoint, CheckpointError> {
        let path = path.as_ref();
        let corrupt = |e: safetensors::SafeTensorError| CheckpointError::Corrupt {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(corrupt)?;
        let metadata = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        let st = SafeTensors::deserialize(bytes).map_err(corrupt)?;
        let tensors = st
            .iter()
            .map(|(name, view)| (name.to_string(), decode(&view)))
            .collect();
        Ok(Checkpoint {
            path: path.to_path_buf(),
            tensors,
            metadata,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The user's metadata (without the optimiser's `adam.*` keys).
    pub fn metadata(&self) -> BTreeMap<String, String> {
        self.metadata
            .iter()
            .filter(|(k, _)| !k.starts_with(ADAM_PREFIX))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// Every tensor name in the file.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// A tensor of the file in its stored type (None when absent or not
    /// F32/F64).
    pub fn tensor(&self, name: &str) -> Option<&Tensor> {
        match self.tensors.get(name) {
            Some(Entry::Tensor(t)) => Some(t),
            _ => None,
        }
    }

    /// Does the file hold an optimiser state?
    pub fn has_optimizer_state(&self) -> bool {
        self.metadata.contains_key(ADAM_STEP_KEY)
    }

    /// Copy the file's tensors into `module`'s parameters and buffers,
    /// cast to each one's type and device. Strict: every module tensor must
    /// be in the file and every file tensor (but `adam.*` and
    /// `num_batches_tracked`) in the module. Not strict: missing and
    /// unexpected tensors are skipped. Wrong shapes and types are errors
    /// either way; nothing is changed unless everything fits.
    pub fn load_module(&self, module: &dyn Module, strict: bool) -> Result<(), CheckpointError> {
        let targets = targets(module, &self.path)?;
        let mut mismatch = Mismatch::new(&self.path);
        let mut plan = Vec::new();
        for (name, target) in &targets {
            match self.tensors.get(name) {
                None if strict => mismatch.missing.push(name.clone()),
                None => {}
                Some(entry) => {
                    if let Some(t) = self.check(name, entry, target.value().shape(), &mut mismatch)
                    {
                        plan.push((target, t));
                    }
                }
            }
        }
        if strict {
            mismatch.unexpected = self
                .tensors
                .keys()
                .filter(|n| !n.starts_with(ADAM_PREFIX) && !ignored(n) && !targets.contains_key(*n))
                .cloned()
                .collect();
        }
        mismatch.into_result()?;
        for (target, t) in plan {
            let current = target.value();
            let t = t.to_dtype(current.dtype()).to_device(current.device());
            match target {
                Target::Param(p) => p.set_value(t),
                Target::Buffer(b) => b.set(t),
            }
        }
        Ok(())
    }

    /// Restore `adam`'s step count and moments. Every moment in the file
    /// must belong to one of the optimiser's parameters, with its shape, and
    /// come with its partner and its step count.
    pub fn load_optimizer(&self, adam: &mut Adam) -> Result<(), CheckpointError> {
        let steps: u64 = self.parse_metadata(ADAM_STEP_KEY)?;
        let param_steps: BTreeMap<String, u64> = self.parse_metadata(ADAM_PARAM_STEPS_KEY)?;
        let params: HashMap<&str, &Var> =
            adam.params().iter().map(|(n, p)| (n.as_str(), p)).collect();
        let mut mismatch = Mismatch::new(&self.path);
        let mut names: Vec<&str> = self
            .tensors
            .keys()
            .filter_map(|k| k.strip_prefix(ADAM_M).or_else(|| k.strip_prefix(ADAM_V)))
            .collect();
        names.extend(param_steps.keys().map(String::as_str));
        names.sort_unstable();
        names.dedup();
        let mut state = BTreeMap::new();
        for name in names {
            let (m_key, v_key) = (format!("{ADAM_M}{name}"), format!("{ADAM_V}{name}"));
            let Some(param) = params.get(name) else {
                for key in [&m_key, &v_key] {
                    if self.tensors.contains_key(key) {
                        mismatch.unexpected.push(key.clone());
                    }
                }
                if param_steps.contains_key(name) {
                    mismatch
                        .unexpected
                        .push(format!("{ADAM_PARAM_STEPS_KEY}[{name}]"));
                }
                continue;
            };
            let value = param.value();
            let mut moment = |key: &String| match self.tensors.get(key) {
                None => {
                    mismatch.missing.push(key.clone());
                    None
                }
                Some(e) => self
                    .check(key, e, value.shape(), &mut mismatch)
                    .map(|t| t.to_dtype(value.dtype()).to_device(value.device())),
            };
            let (m, v) = (moment(&m_key), moment(&v_key));
            let step = param_steps.get(name).copied();
            if step.is_none() {
                mismatch
                    .missing
                    .push(format!("{ADAM_PARAM_STEPS_KEY}[{name}]"));
            }
            if let (Some(m), Some(v), Some(step)) = (m, v, step) {
                state.insert(name.to_string(), AdamState { step, m, v });
            }
        }
        mismatch.into_result()?;
        adam.restore(steps, state);
        Ok(())
    }

    /// The entry as a tensor when its type and shape fit; else noted.
    fn check(
        &self,
        name: &str,
        entry: &Entry,
        expected: &[usize],
        mismatch: &mut Mismatch,
    ) -> Option<Tensor> {
        if entry.shape() != expected {
            mismatch.wrong_shape.push(WrongShape {
                name: name.to_string(),
                in_file: entry.shape().to_vec(),
                expected: expected.to_vec(),
            });
            return None;
        }
        match entry {
            Entry::Tensor(t) => Some(t.clone()),
            Entry::Unsupported { dtype, .. } => {
                mismatch.wrong_dtype.push((name.to_string(), dtype.clone()));
                None
            }
        }
    }

    fn parse_metadata<T: serde::de::DeserializeOwned>(
        &self,
        key: &str,
    ) -> Result<T, CheckpointError> {
        let err = |reason: String| CheckpointError::Metadata {
            path: self.path.clone(),
            key: key.to_string(),
            reason,
        };
        let text = self
            .metadata
            .get(key)
            .ok_or_else(|| err("missing: the file holds no optimiser state".to_string()))?;
        serde_json::from_str(text).map_err(|e| err(format!("cannot parse {text:?}: {e}")))
    }
}

/// The module's tensors by name; a name reported twice is an error.
fn targets(module: &dyn Module, path: &Path) -> Result<BTreeMap<String, Target>, CheckpointError> {
    let mut out = BTreeMap::new();
    let mut duplicate = None;
    module.visit_params("", &mut |n, p| {
        if out
            .insert(n.to_string(), Target::Param(p.clone()))
            .is_some()
        {
            duplicate.get_or_insert_with(|| n.to_string());
        }
    });
    module.visit_buffers("", &mut |n, b| {
        if out
            .insert(n.to_string(), Target::Buffer(b.clone()))
            .is_some()
        {
            duplicate.get_or_insert_with(|| n.to_string());
        }
    });
    match duplicate {
        Some(name) => Err(CheckpointError::DuplicateName {
            path: path.to_path_buf(),
            name,
        }),
        None => Ok(out),
    }
}

fn decode(view: &safetensors::tensor::TensorView<'_>) -> Entry {
    let (bytes, shape) = (view.data(), view.shape());
    match view.dtype() {
        Dtype::F32 => Entry::Tensor(Tensor::from_vec(
            bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("chunk of 4")))
                .collect(),
            shape,
        )),
        Dtype::F64 => Entry::Tensor(Tensor::from_vec(
            bytes
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("chunk of 8")))
                .collect(),
            shape,
        )),
        other => Entry::Unsupported {
            dtype: format!("{other:?}"),
            shape: shape.to_vec(),
        },
    }
}

/// A tensor's bytes, little-endian, as safetensors stores them.
struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl Raw {
    fn new(t: &Tensor) -> Raw {
        let host = t.to_device(tensor::Device::Cpu);
        let (dtype, bytes) = match host.cpu_storage() {
            CpuStorage::F32(v) => (Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            CpuStorage::F64(v) => (Dtype::F64, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        };
        Raw {
            dtype,
            shape: host.shape().to_vec(),
            bytes,
        }
    }
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Save `module`'s parameters and buffers, `adam`'s state when given, and
/// `metadata` (whose keys must not start with `adam.`) to `path`, atomically.
pub fn save(
    path: impl AsRef<Path>,
    module: &dyn Module,
    adam: Option<&Adam>,
    metadata: &BTreeMap<String, String>,
) -> Result<(), CheckpointError> {
    let path = path.as_ref();
    let mut tensors: BTreeMap<String, Raw> = BTreeMap::new();
    for (name, target) in targets(module, path)? {
        tensors.insert(name, Raw::new(&target.value()));
    }
    let mut info: HashMap<String, String> = HashMap::new();
    for (k, v) in metadata {
        if k.starts_with(ADAM_PREFIX) {
            return Err(CheckpointError::Metadata {
                path: path.to_path_buf(),
                key: k.clone(),
                reason: "keys starting with 'adam.' are reserved for the optimiser state"
                    .to_string(),
            });
        }
        info.insert(k.clone(), v.clone());
    }
    if let Some(adam) = adam {
        let mut param_steps = BTreeMap::new();
        for (name, st) in adam.state() {
            tensors.insert(format!("{ADAM_M}{name}"), Raw::new(&st.m));
            tensors.insert(format!("{ADAM_V}{name}"), Raw::new(&st.v));
            param_steps.insert(name.clone(), st.step);
        }
        info.insert(ADAM_STEP_KEY.to_string(), adam.steps().to_string());
        info.insert(
            ADAM_PARAM_STEPS_KEY.to_string(),
            serde_json::to_string(&param_steps).expect("a map of numbers serialises"),
        );
        let schedule = adam.schedule();
        let config = serde_json::json!({
            "lr": adam.base_lr(),
            "beta1": adam.beta1,
            "beta2": adam.beta2,
            "eps": adam.eps,
            "step_lr_every": schedule.map(|s| s.every),
            "step_lr_factor": schedule.map(|s| s.factor),
        });
        info.insert(ADAM_CONFIG_KEY.to_string(), config.to_string());
    }
    let bytes = safetensors::serialize(tensors.iter().map(|(n, r)| (n.as_str(), r)), Some(info))
        .map_err(|e| CheckpointError::Serialize {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    write_atomic(path, &bytes).map_err(CheckpointError::Write)
}

/// Read `path` and load it into `module` (strictly) and, when given, `adam`;
/// returns the user's metadata.
pub fn load(
    path: impl AsRef<Path>,
    module: &dyn Module,
    adam: Option<&mut Adam>,
) -> Result<BTreeMap<String, String>, CheckpointError> {
    let ckpt = Checkpoint::read(path)?;
    ckpt.load_module(module, true)?;
    if let Some(adam) = adam {
        ckpt.load_optimizer(adam)?;
    }
    Ok(ckpt.metadata())
}

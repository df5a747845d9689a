//! The network's own loaders under damaged files: a `train` checkpoint and
//! a PyTorch-style state_dict of the tiny network, mutated (bytes of the
//! header, edits of its JSON), each fed to `weights::load_model` (preset
//! from the file, and given as tiny and as paper), to the `--resume` path
//! (`checkpoints::resume`) and to the `--init` path (`weights::init_from`).
//! None may panic; every refusal names the file. A hand-made case, a
//! state_dict whose stem weight has rank 0, used to panic in `load_model`.

mod support;

use std::collections::BTreeMap;
use std::path::Path;

use autograd::Var;
use dispsegnet::loss::LossWeights;
use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::train::{checkpoints, TrainConfig};
use dispsegnet::weights::{init_from, load_model};
use layers::optim::Adam;
use layers::{Buffer, Module};
use proptest::prelude::*;
use proptest::test_runner::TestRunner;
use support::mutate::{apply, edit_header, edits, header_edit};
use support::temp_dir;
use tensor::Tensor;

const SEED: u64 = 0x0017_f033;

fn runner(cases: u32) -> TestRunner {
    support::mutate::runner(cases, SEED)
}

/// Every loader on the file at `path`; a refusal must name the file.
/// Returns how many loaders accepted it.
fn load_everywhere(path: &Path) -> Result<usize, TestCaseError> {
    let name = path.file_name().unwrap().to_str().unwrap().to_string();
    let cfg = TrainConfig::default();
    let mut results: Vec<Result<(), String>> = Vec::new();
    for preset in [None, Some(Preset::Tiny), Some(Preset::Paper)] {
        results.push(
            load_model(path, preset)
                .map(|_| ())
                .map_err(|e| format!("{e:#}")),
        );
    }
    let model = DispSegNet::new(cfg.model_config(), 1).unwrap();
    let mut adam = Adam::new(model.named_params(), cfg.lr);
    results.push(
        checkpoints::resume(path, &model, &mut adam, &cfg)
            .map(|_| ())
            .map_err(|e| format!("{e:#}")),
    );
    results.push(init_from(path, &model, Preset::Tiny).map_err(|e| format!("{e:#}")));
    let mut accepted = 0;
    for r in results {
        match r {
            Ok(()) => accepted += 1,
            Err(e) => prop_assert!(e.contains(&name), "the error names no file: {e}"),
        }
    }
    Ok(accepted)
}

/// A `train` checkpoint (with Adam's state and the run's metadata) and a
/// bare state_dict of the tiny network, as bytes.
fn valid_files(dir: &Path) -> [Vec<u8>; 2] {
    let cfg = TrainConfig::default();
    let model = DispSegNet::new(cfg.model_config(), 2).unwrap();
    let adam = Adam::new(model.named_params(), cfg.lr);
    let ckpt =
        checkpoints::save(dir, "a run", &model, &adam, &cfg, &LossWeights::empty(), 3).unwrap();
    let state_dict = dir.join("state_dict.safetensors");
    layers::checkpoint::save(&state_dict, &model, None, &BTreeMap::new()).unwrap();
    [
        std::fs::read(ckpt).unwrap(),
        std::fs::read(state_dict).unwrap(),
    ]
}

fn header_len(bytes: &[u8]) -> usize {
    8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize
}

#[test]
fn the_networks_loaders_never_panic_on_damaged_files() {
    let dir = temp_dir("fuzz-loaders");
    let files = valid_files(&dir);
    let path = dir.join("fuzz.safetensors");
    let t0 = std::time::Instant::now();
    let accepted = std::cell::Cell::new(0usize);
    // Undamaged, the checkpoint loads everywhere but as the paper preset;
    // the state_dict nowhere else either, nor where a step is needed.
    for (valid, loads) in files.iter().zip([4, 3]) {
        std::fs::write(&path, valid).unwrap();
        assert_eq!(load_everywhere(&path).unwrap(), loads, "an undamaged file");
        runner(100)
            .run(&edits(), |e| {
                std::fs::write(&path, apply(valid, &e, header_len(valid))).unwrap();
                accepted.set(accepted.get() + load_everywhere(&path)?);
                Ok(())
            })
            .unwrap();
        runner(100)
            .run(&prop::collection::vec(header_edit(), 1..=3), |e| {
                std::fs::write(&path, edit_header(valid, &e)).unwrap();
                accepted.set(accepted.get() + load_everywhere(&path)?);
                Ok(())
            })
            .unwrap();
    }
    eprintln!(
        "loaders: 400 damaged files x 5 loaders in {:.1} s, {} loads accepted",
        t0.elapsed().as_secs_f64(),
        accepted.get()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The tiny network's tensors by name, one of them replaced.
struct Tensors(Vec<(String, Var)>, Vec<(String, Buffer)>);

impl Module for Tensors {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        for (n, p) in &self.0 {
            f(&layers::join(prefix, n), p);
        }
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        for (n, b) in &self.1 {
            f(&layers::join(prefix, n), b);
        }
    }
    fn set_training(&self, _training: bool) {}
}

#[test]
fn a_stem_weight_of_rank_zero_is_refused_naming_the_file_and_the_tensor() {
    let dir = temp_dir("rank0-stem");
    let model = DispSegNet::new(TrainConfig::default().model_config(), 2).unwrap();
    let params = model
        .named_params()
        .into_iter()
        .map(|(n, p)| match n.as_str() {
            "trunk.stem.conv.weight" => (n, Var::param(Tensor::scalar(0.5, p.value().dtype()))),
            _ => (n, p),
        })
        .collect();
    let file = Tensors(params, model.named_buffers());
    let path = dir.join("rank0.safetensors");
    layers::checkpoint::save(&path, &file, None, &BTreeMap::new()).unwrap();
    // As the tiny network (guessed or given) the stem is the one tensor
    // that does not fit, and is named; as the paper's, every tensor's
    // shape is wrong and the message names the first ten.
    for preset in [None, Some(Preset::Tiny), Some(Preset::Paper)] {
        let e = format!("{:#}", load_model(&path, preset).err().expect("refused"));
        assert!(e.contains("rank0.safetensors"), "{e}");
        if preset != Some(Preset::Paper) {
            assert!(e.contains("trunk.stem.conv.weight ([] in the file"), "{e}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

//! A loss term of one's own in the real training loop
//! (`train::train_with`'s `extra`): computed and weighted into the total
//! on every step, written to `log.jsonl` under its name, recorded in the
//! checkpoints, and refused where its name is a built-in term's.

mod support;

use std::path::Path;

use autograd::Var;
use dispsegnet::loss::{Loss, LossCache, LossInputs, LossTerm, LossWeights};
use dispsegnet::model::Outputs;
use dispsegnet::train::checkpoints::{self, EXTRA_TERMS_KEY};
use dispsegnet::train::{train_with, Progress, TrainConfig};
use layers::checkpoint::Checkpoint;
use support::temp_dir;

/// The mean refined left disparity, under any name.
struct MeanDisp(&'static str);

impl LossTerm for MeanDisp {
    fn name(&self) -> &str {
        self.0
    }
    fn compute(&self, out: &Outputs, _: &LossInputs, _: &mut LossCache) -> Var {
        out.left.disp.mean_all()
    }
}

/// Two steps on five generated 64×128 pairs, a checkpoint after each.
fn config(out: &Path, data: &Path) -> TrainConfig {
    TrainConfig {
        out: out.to_path_buf(),
        synth_dir: data.to_path_buf(),
        synth_count: 5,
        synth_size: (64, 128),
        crop: (64, 128),
        steps: 2,
        checkpoint_every: 1,
        validate_every: 100,
        val_pairs: 1,
        ..Default::default()
    }
}

#[test]
fn an_extra_term_is_trained_logged_and_checkpointed() {
    let dir = temp_dir("extra-terms");
    let cfg = config(&dir.join("run"), &dir.join("data"));
    let extra = Loss::default().with(MeanDisp("mean_disp"), 0.5).unwrap();
    train_with(&cfg, None, Progress::Quiet, &extra).unwrap();

    // Every step logs the term, and the loss is the weighted sum with it.
    let mut weights = cfg.loss_weights();
    weights.set("mean_disp", 0.5);
    let log = std::fs::read_to_string(cfg.out.join("log.jsonl")).unwrap();
    let steps: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|r: &serde_json::Value| r.get("loss").is_some())
        .collect();
    assert_eq!(steps.len(), 2);
    for s in &steps {
        let terms = s["terms"].as_object().unwrap();
        assert!(terms["mean_disp"].as_f64().unwrap() > 0.0, "{s}");
        let sum: f64 = terms
            .iter()
            .map(|(n, v)| weights.get(n).unwrap() * v.as_f64().unwrap())
            .sum();
        let loss = s["loss"].as_f64().unwrap();
        assert!((loss - sum).abs() < 1e-5 * loss.abs(), "{loss} != {sum}");
    }

    // The checkpoints record the term and its weight; a resume reads them.
    let (_, last) = checkpoints::list(&cfg.out).pop().unwrap();
    let meta = Checkpoint::read(&last).unwrap().metadata().clone();
    assert_eq!(meta[EXTRA_TERMS_KEY], r#"{"mean_disp":0.5}"#);
    let model = dispsegnet::model::DispSegNet::new(cfg.model_config(), 0).unwrap();
    let mut adam = dispsegnet::train::replicas::optimizer(&cfg, &model);
    let r = checkpoints::resume(&last, &model, &mut adam, &cfg).unwrap();
    let mut recorded = LossWeights::empty();
    recorded.set("mean_disp", 0.5);
    assert_eq!(r.extra_terms, recorded);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_extra_term_may_not_take_a_built_in_name_or_a_bad_weight() {
    let dir = temp_dir("extra-term-clash");
    let cfg = config(&dir.join("run"), &dir.join("data"));
    let clash = Loss::default()
        .with(MeanDisp("ref.photometric.left"), 1.0)
        .unwrap();
    let e = train_with(&cfg, None, Progress::Quiet, &clash).unwrap_err();
    assert_eq!(
        e.to_string(),
        "loss term 'ref.photometric.left': the loss already has a term of this name"
    );
    assert!(!cfg.out.exists(), "nothing is written before the refusal");
    let e = Loss::default()
        .with(MeanDisp("mine"), -1.0)
        .err()
        .unwrap()
        .to_string();
    assert_eq!(
        e,
        "loss term 'mine': weight -1: a loss weight must be a number >= 0"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The refined left disparity itself: not a scalar.
struct PerPixel;

impl LossTerm for PerPixel {
    fn name(&self) -> &str {
        "per_pixel"
    }
    fn compute(&self, out: &Outputs, _: &LossInputs, _: &mut LossCache) -> Var {
        out.left.disp.clone()
    }
}

#[test]
fn a_term_whose_value_is_not_a_scalar_is_refused_before_anything_is_written() {
    let dir = temp_dir("extra-term-not-scalar");
    let cfg = config(&dir.join("run"), &dir.join("data"));
    let extra = Loss::default().with(PerPixel, 0.1).unwrap();
    let e = train_with(&cfg, None, Progress::Quiet, &extra).unwrap_err();
    assert_eq!(
        e.to_string(),
        "loss term 'per_pixel': its value must be a scalar (one element), not of shape [1, 1, 64, 128]"
    );
    assert!(!cfg.out.exists(), "nothing is written before the refusal");
    assert!(!dir.join("data").exists(), "no data generated either");
    let _ = std::fs::remove_dir_all(&dir);
}

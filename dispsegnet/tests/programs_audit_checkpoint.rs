//! `audit --checkpoint` reads a checkpoint's settings as `train --resume`
//! does: one from before `--losses`, and one of an `--occlusion-mask` run
//! as `train` wrote them before the mask was a setting (the masked terms
//! recorded as extra terms, the photometric ones left out), audit the
//! terms their run trained on.

mod support;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::train::TrainConfig;
use support::temp_dir;

fn audit(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_audit"))
        .args(args)
        .output()
        .expect("audit runs")
}

/// A tiny network's checkpoint at step 1 whose settings are the default
/// run's changed by `edit`, with `extra` as its extra loss terms.
fn checkpoint(
    path: &Path,
    edit: impl Fn(&mut serde_json::Map<String, serde_json::Value>),
    extra: &str,
) {
    let mut cfg = serde_json::to_value(TrainConfig::default()).unwrap();
    let m = cfg.as_object_mut().unwrap();
    m.remove("occlusion_mask");
    edit(m);
    let mut meta = BTreeMap::new();
    meta.insert("preset".to_string(), "tiny".to_string());
    meta.insert("step".to_string(), "1".to_string());
    meta.insert("train_config".to_string(), cfg.to_string());
    meta.insert("extra_loss_terms".to_string(), extra.to_string());
    let model = DispSegNet::preset(Preset::Tiny, 0);
    layers::checkpoint::save(path, &model, None, &meta).unwrap();
}

/// `audit --checkpoint path` of the term `term` alone (no parameter):
/// it must pass, show the term's row and call no term one it cannot
/// compute.
#[track_caller]
fn audits_the_term(path: &Path, term: &str) {
    let o = audit(&[
        "--checkpoint",
        path.to_str().unwrap(),
        "--terms",
        term,
        "--params",
        "",
    ]);
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    );
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains(&format!("term {term}")), "{out}");
    assert!(!out.contains("cannot compute"), "{out}");
}

#[test]
fn a_checkpoint_from_before_losses_is_audited() {
    let dir = temp_dir("audit-before-losses");
    let path = dir.join("old.safetensors");
    checkpoint(
        &path,
        |m| {
            m.remove("losses");
            m.insert("no_smoothness".into(), true.into());
            m.insert("no_segmentation".into(), false.into());
            m.insert("no_refine".into(), false.into());
        },
        "{}",
    );
    audits_the_term(&path, "ref.consistency.left");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_occlusion_mask_runs_checkpoint_audits_its_masked_terms() {
    let dir = temp_dir("audit-occlusion");
    let path = dir.join("masked.safetensors");
    let (init, refined) = (0.3 * 0.8, 0.7 * 0.8);
    let extra = format!(
        "{{\"init.occluded_photometric.left\":{init},\"init.occluded_photometric.right\":{init},\
         \"ref.occluded_photometric.left\":{refined},\"ref.occluded_photometric.right\":{refined}}}"
    );
    checkpoint(
        &path,
        |m| {
            m.insert("losses".into(), "init.c,init.r,ref.c,ref.s,seg".into());
        },
        &extra,
    );
    audits_the_term(&path, "ref.occluded_photometric.right");
    let _ = std::fs::remove_dir_all(&dir);
}

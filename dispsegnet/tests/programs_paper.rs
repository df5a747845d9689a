//! The paper's protocol as a user runs it: loss terms by the names of the
//! paper's table (`--losses` and its shorthands), a fine-tune from
//! `--init`, `eval --data synthetic` with the split named and D1 on
//! foreground and background, and `infer --postprocess`.

mod support;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use autograd::Var;
use dispsegnet::data::{Loader, LoaderConfig};
use dispsegnet::evaluate::{evaluate, predict, sample_images};
use dispsegnet::loss::{total_loss, LossInputs};
use dispsegnet::output::write_disparity_png;
use dispsegnet::train::log::{Record, StepRecord, ValidationRecord};
use dispsegnet::train::{open_data, TrainConfig};
use dispsegnet::weights::load_model;
use layers::checkpoint::Checkpoint;
use layers::Module;
use support::{run, small_train, stderr, temp_dir};
use tensor::{DType, Tensor};

/// A two-step run into `out` with `more` flags; its last checkpoint.
fn train_two_steps(out: &Path, data: &Path, more: &[&str]) -> PathBuf {
    let o = run("train", &small_train(out, data, "2", ["2", "2"], more));
    assert!(o.status.success(), "train {more:?}: {}", stderr(&o));
    out.join("checkpoints/step-0000002.safetensors")
}

/// The first step record of a run's log.
fn first_step(run: &Path) -> StepRecord {
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    log.lines()
        .filter_map(|l| serde_json::from_str::<Record>(l).ok())
        .find_map(|r| match r {
            Record::Step(s) => Some(s),
            _ => None,
        })
        .expect("a step in the log")
}

/// The first validation record of a run's log.
fn first_validation(run: &Path) -> ValidationRecord {
    let log = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    log.lines()
        .filter_map(|l| serde_json::from_str::<Record>(l).ok())
        .find_map(|r| match r {
            Record::Validation(v) => Some(v),
            _ => None,
        })
        .expect("a validation in the log")
}

/// The `losses` a checkpoint's run recorded, and whether it has tensors
/// of the refinement stage.
fn recorded(ckpt: &Path) -> (String, bool) {
    let c = Checkpoint::read(ckpt).unwrap();
    let cfg: serde_json::Value = serde_json::from_str(&c.metadata()["train_config"]).unwrap();
    let refine = c.names().any(|n| n.starts_with("refine."));
    (cfg["losses"].as_str().unwrap().to_string(), refine)
}

#[test]
fn loss_terms_by_the_papers_names_and_their_shorthands() {
    let dir = temp_dir("losses");
    let data = dir.join("data");
    let cases: [(&str, &[&str], &str, bool); 6] = [
        (
            "all",
            &[],
            "init.p,init.c,init.r,ref.p,ref.c,ref.s,seg",
            true,
        ),
        ("one-init", &["--losses", "init.p"], "init.p", false),
        ("one-ref", &["--losses", "ref.s"], "ref.s", true),
        (
            "no-refine",
            &["--no-refine"],
            "init.p,init.c,init.r,seg",
            false,
        ),
        (
            "no-smoothness",
            &["--no-smoothness"],
            "init.p,init.c,init.r,ref.p,ref.c,seg",
            true,
        ),
        (
            "no-segmentation",
            &["--no-segmentation"],
            "init.p,init.c,init.r,ref.p,ref.c,ref.s",
            true,
        ),
    ];
    for (name, flags, losses, refine) in cases {
        let ckpt = train_two_steps(&dir.join(name), &data, flags);
        assert_eq!(recorded(&ckpt), (losses.to_string(), refine), "{name}");
    }
    // The log holds exactly the terms asked for (both views of each).
    let first = first_step(&dir.join("one-init"));
    let terms: Vec<&str> = first.terms.keys().map(|k| k.as_str()).collect();
    assert_eq!(terms, ["init.photometric.left", "init.photometric.right"]);
    // A resume with other terms warns; no terms at all is refused.
    let ckpt = dir.join("one-init/checkpoints/step-0000002.safetensors");
    let more = ["--losses", "init.p,seg", "--resume", ckpt.to_str().unwrap()];
    let o = run(
        "train",
        &small_train(&dir.join("one-init"), &data, "3", ["2", "2"], &more),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("losses: \"init.p,seg\" here"),
        "{}",
        stderr(&o)
    );
    let o = run(
        "train",
        &small_train(&dir.join("none"), &data, "2", ["2", "2"], &["--losses", ""]),
    );
    assert!(
        !o.status.success() && stderr(&o).contains("--losses"),
        "{}",
        stderr(&o)
    );
    let o = run(
        "train",
        &small_train(
            &dir.join("bad"),
            &data,
            "2",
            ["2", "2"],
            &["--losses", "init.x"],
        ),
    );
    assert!(
        !o.status.success() && stderr(&o).contains("init.x"),
        "{}",
        stderr(&o)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The loss of `ckpt`'s weights on the first training pair of a run of
/// `cfg`, computed here as the training step computes it.
fn loss_on_first_pair(ckpt: &Path, cfg: &TrainConfig) -> f64 {
    let model = load_model(ckpt, None).unwrap();
    model.train();
    let (train_set, _) = open_data(cfg, true).unwrap();
    let mut loader = Loader::new(
        Arc::clone(&train_set),
        LoaderConfig {
            crop: Some(cfg.crop),
            seed: cfg.seed,
            shuffle: true,
            workers: cfg.workers,
            ..Default::default()
        },
    )
    .unwrap();
    let s = loader.next().unwrap().unwrap();
    let (left, right) = sample_images(&s, DType::F32);
    let labels = s.labels.as_ref().map(|l| {
        let v: Vec<f32> = l.iter().map(|&x| x as f32).collect();
        Tensor::from_vec(v, &[1, s.height, s.width])
    });
    let out = model.forward(&Var::constant(left.clone()), &Var::constant(right.clone()));
    let inputs = LossInputs {
        left,
        right,
        labels,
    };
    total_loss(&out, &inputs, &cfg.loss_weights())
        .unwrap()
        .0
        .value()
        .item()
}

#[test]
fn a_fine_tune_starts_from_the_checkpoints_weights_with_a_fresh_optimiser() {
    let dir = temp_dir("init");
    let data = dir.join("data");
    let pretrained = train_two_steps(&dir.join("pretrain"), &data, &[]);
    let tune = dir.join("tune");
    let o = run(
        "train",
        &small_train(
            &tune,
            &data,
            "1",
            ["1", "1"],
            &["--init", pretrained.to_str().unwrap()],
        ),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let first = first_step(&tune);
    assert_eq!(first.step, 1);
    let cfg = TrainConfig {
        synth_dir: data.clone(),
        synth_count: 5,
        synth_size: (64, 128),
        crop: (64, 128),
        ..TrainConfig::default()
    };
    let expected = loss_on_first_pair(&pretrained, &cfg);
    assert!(
        (first.loss - expected).abs() <= 1e-6 * expected.abs(),
        "first loss of the fine-tune {} against the checkpoint's loss on that pair {expected}",
        first.loss
    );
    // The fine-tune's step-0 validation runs in evaluation mode, on the
    // running statistics: it equals the pretrained checkpoint's own
    // evaluation of that pair only if --init loaded them (the first loss,
    // in training mode, uses the batch's statistics instead).
    let at_start = first_validation(&tune);
    assert_eq!(at_start.validation_step, 0);
    let pretrained_model = load_model(&pretrained, None).unwrap();
    let epe_of = |model: &dispsegnet::model::DispSegNet| {
        let (_, val_set) = open_data(&cfg, true).unwrap();
        evaluate(model, val_set.as_ref(), 0..1, false, |_, _| Ok(()))
            .unwrap()
            .raw
            .epe
            .unwrap()
    };
    let expected = epe_of(&pretrained_model);
    let got = at_start.epe.unwrap();
    assert!(
        (got - expected).abs() <= 1e-6 * expected,
        "the fine-tune's step-0 EPE {got} against the checkpoint's {expected}"
    );
    // ... which the statistics change: with fresh ones it differs.
    for (name, b) in pretrained_model.named_buffers() {
        let fresh = if name.ends_with("running_var") {
            1.0
        } else {
            0.0
        };
        b.set(b.get().mul_scalar(0.0).add_scalar(fresh));
    }
    let fresh = epe_of(&pretrained_model);
    assert!(
        (fresh - expected).abs() > 1e-4 * expected,
        "fresh statistics give the same EPE {fresh}: the check above could not fail"
    );
    // A fresh optimiser: one step taken, not the pretraining's two plus one.
    let tuned = tune.join("checkpoints/step-0000001.safetensors");
    let model = load_model(&tuned, None).unwrap();
    let mut adam = layers::Adam::new(model.named_params(), 1e-3);
    Checkpoint::read(&tuned)
        .unwrap()
        .load_optimizer(&mut adam)
        .unwrap();
    assert_eq!(adam.steps(), 1);
    // Another network is refused, naming the tensors that do not fit.
    let no_refine = train_two_steps(&dir.join("no-refine"), &data, &["--no-refine"]);
    let o = run(
        "train",
        &small_train(
            &dir.join("bad"),
            &data,
            "1",
            ["1", "1"],
            &["--init", no_refine.to_str().unwrap()],
        ),
    );
    let err = stderr(&o);
    assert!(!o.status.success() && !err.contains("panicked"), "{err}");
    assert!(
        err.contains("--init") && err.contains("missing from the file: refine."),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_takes_train_data_names_the_split_and_gives_foreground_d1() {
    let dir = temp_dir("eval-data");
    let data = dir.join("data");
    let ckpt = train_two_steps(&dir.join("run"), &data, &[]);
    let json = dir.join("eval.json");
    let o = run(
        "eval",
        &[
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--data",
            "synthetic",
            "--synth-dir",
            data.to_str().unwrap(),
            "--synth-count",
            "5",
            "--synth-size",
            "64x128",
            "--out",
            json.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        table.contains("1 pairs from KITTI layout in")
            && table.contains("pairs 5-5 of 5 (split val)"),
        "{table}"
    );
    assert!(
        table.contains("D1-all on foreground (Cityscapes things)"),
        "{table}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report["data"].as_str().unwrap().contains("split val"));
    assert!(
        report["d1_fg"].is_number() && report["d1_bg"].is_number(),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn infer_postprocess_writes_the_post_processed_disparity() {
    let dir = temp_dir("infer-post");
    let data = dir.join("data");
    let trained = train_two_steps(&dir.join("run"), &data, &[]);
    // Two steps leave both views' disparities smooth and consistent, so the
    // left-right check would pass everywhere: large random weights in the
    // refinement's last layer make them disagree, and post-processing show.
    let model = load_model(&trained, None).unwrap();
    for (name, p) in model.named_params() {
        if name == "refine.out.weight" {
            let shape = p.value().shape().to_vec();
            p.set_value(Tensor::randn(
                &shape,
                0.0,
                20.0,
                DType::F32,
                &mut tensor::Rng::new(5),
            ));
        }
    }
    let ckpt = dir.join("noisy.safetensors");
    layers::checkpoint::save(&ckpt, &model, None, &Default::default()).unwrap();
    let kitti = support::generated_kitti(&data);
    let (left, right) = (
        kitti.join("image_2/000000_10.png"),
        kitti.join("image_3/000000_10.png"),
    );
    let out = dir.join("infer");
    let o = run(
        "infer",
        &[
            "--left",
            left.to_str().unwrap(),
            "--right",
            right.to_str().unwrap(),
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--postprocess",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // The same pair through the library, post-processed, written alike.
    let model = load_model(&ckpt, None).unwrap();
    let img = |p: &Path| {
        let rgb = dispsegnet::data::png_io::read_rgb8(p).unwrap();
        Tensor::from_vec(
            dispsegnet::data::rgb8_to_chw(&rgb.data, rgb.height, rgb.width),
            &[1, 3, rgb.height, rgb.width],
        )
    };
    let pred = predict(&model, &img(&left), &img(&right));
    let post: Vec<f32> = pred
        .postprocessed()
        .to_vec_f64()
        .iter()
        .map(|&v| v as f32)
        .collect();
    let expected = dir.join("expected.png");
    write_disparity_png(&expected, &post, pred.width, pred.height).unwrap();
    let written = std::fs::read(out.join("disparity.png")).unwrap();
    assert!(
        written == std::fs::read(&expected).unwrap(),
        "infer --postprocess wrote another disparity than the post-processed prediction"
    );
    // ... which is not the raw one (the flag is not ignored).
    let raw: Vec<f32> = pred.disp.to_vec_f64().iter().map(|&v| v as f32).collect();
    write_disparity_png(&expected, &raw, pred.width, pred.height).unwrap();
    assert!(
        written != std::fs::read(&expected).unwrap(),
        "post-processing changed nothing"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ablation_trains_the_six_rows_writes_the_tables_and_skips_finished_runs() {
    let dir = temp_dir("ablation");
    let out = dir.join("out");
    let args = |steps: &str| -> Vec<String> {
        [
            "--seeds",
            "1",
            "--steps",
            steps,
            "--crop",
            "64x128",
            "--synth-count",
            "5",
            "--synth-size",
            "64x128",
            "--synth-dir",
            dir.join("data").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            // Accepted (on the CPU it changes nothing).
            "--precision",
            "fp32",
        ]
        .map(String::from)
        .to_vec()
    };
    let o = run("ablation", &args("2"));
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("ablation.md")).unwrap();
    for row in 1..=6 {
        assert!(
            md.contains(&format!("\n| {row} |")),
            "row {row} missing: {md}"
        );
        assert!(out.join(format!("row{row}-seed0/summary.json")).is_file());
        assert!(out
            .join(format!("row{row}-seed0/ablation-run.json"))
            .is_file());
    }
    assert!(
        md.contains("paper's NOC") && md.contains("| 5.93 | 6.32 |"),
        "{md}"
    );
    // The paired comparisons lead; one seed has no spread to show.
    assert!(
        md.find("## Paired differences").unwrap() < md.find("## Each row").unwrap(),
        "{md}"
    );
    assert!(md.contains("| 2 → 4 | +ref.s | 1 |"), "{md}");
    assert!(md.contains("(n = 1)") && !md.contains("± 0.00"), "{md}");
    let runs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ablation.json")).unwrap()).unwrap();
    assert_eq!(runs.as_array().unwrap().len(), 6);
    assert_eq!(runs[0]["pairs"].as_array().unwrap().len(), 1, "{runs}");
    assert!(out.join("ablation.png").is_file());
    // Rows 1 and 3 train no ref.* term: no refinement stage.
    let (_, refine) = recorded(&out.join("row1-seed0/checkpoints/step-0000002.safetensors"));
    assert!(!refine);
    // Started again: every run is finished, nothing is trained again.
    let before = std::fs::read(out.join("row6-seed0/log.jsonl")).unwrap();
    let o = run("ablation", &args("2"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(out.join("row6-seed0/log.jsonl")).unwrap(),
        before
    );
    assert_eq!(
        std::fs::read_to_string(out.join("ablation.md")).unwrap(),
        md
    );
    // Finished runs of other settings are not mixed into another table.
    let o = run("ablation", &args("3"));
    let err = stderr(&o);
    assert!(
        !o.status.success() && err.contains("row1-seed0") && err.contains("steps"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ablation_refuses_a_half_done_run_of_other_settings_and_names_an_unreadable_checkpoint() {
    let dir = temp_dir("ablation-refusals");
    let out = dir.join("out");
    let row1 = out.join("row1-seed0");
    let args = |count: &str| -> Vec<String> {
        [
            "--rows",
            "1,2",
            "--seeds",
            "1",
            "--steps",
            "2",
            "--crop",
            "64x128",
            "--synth-count",
            count,
            "--synth-size",
            "64x128",
            "--synth-dir",
            dir.join("data").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--jobs",
            "2",
            "--threads",
            "1",
            // The validation split of 5 pairs is 1; 2 more past the folder.
            "--val-count",
            "3",
        ]
        .map(String::from)
        .to_vec()
    };
    let o = run("ablation", &args("5"));
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("ablation.md")).unwrap();
    assert!(md.contains("3 generated pairs"), "{md}");
    assert!(!out.join("row3-seed0").exists());
    // A run killed after its last checkpoint, before its summary: it is
    // half-done. Started with another --synth-count it is refused, not
    // resumed under the new settings.
    for f in ["summary.json", "validation.json", "ablation-run.json"] {
        std::fs::remove_file(row1.join(f)).unwrap();
    }
    let o = run("ablation", &args("6"));
    let err = stderr(&o);
    assert!(
        !o.status.success()
            && err.contains("row1-seed0")
            && err.contains("half-done")
            && err.contains("synth_count"),
        "{err}"
    );
    assert!(!row1.join("summary.json").exists(), "resumed: {err}");
    // With its own settings it is resumed and finished.
    let o = run("ablation", &args("5"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(row1.join("ablation-run.json").is_file());
    // A finished run whose checkpoint cannot be read (and whose record is
    // gone) is reported as such, not as a run of other settings.
    std::fs::remove_file(row1.join("ablation-run.json")).unwrap();
    std::fs::write(
        row1.join("checkpoints/step-0000002.safetensors"),
        b"garbage",
    )
    .unwrap();
    let o = run("ablation", &args("5"));
    let err = stderr(&o);
    assert!(
        !o.status.success()
            && err.contains("cannot read this checkpoint")
            && !err.contains("other settings"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

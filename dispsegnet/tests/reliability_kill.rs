//! Killed runs: `train` is killed (SIGKILL) four times at moments drawn
//! from a seeded generator, resumed each time from its newest checkpoint,
//! and must end with the weights and Adam state of an uninterrupted run,
//! bit for bit, and the same log. After every kill, every checkpoint
//! present must load (the resume path of `train`), and the log must read
//! (its last line may be cut short by the kill; the resume drops it).
//! Checked for an ordinary run and for one whose steps from the second on
//! are skipped as non-finite (`--lr 1e30 --skip-nonfinite`), whose log
//! holds NaN losses.

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use dispsegnet::model::DispSegNet;
use dispsegnet::train::checkpoints;
use dispsegnet::train::log::Record;
use dispsegnet::train::TrainConfig;
use layers::checkpoint::Checkpoint;
use layers::optim::Adam;
use layers::Module;
use support::{exe, stderr, temp_dir, tiny_kitti};

const STEPS: u64 = 12;
const KILLS: usize = 4;
const SEED: u64 = 0x5eed_0009;

/// splitmix64: the kill moments, reproducible from `SEED`.
struct Moments(u64);

impl Moments {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn args(data: &Path, out: &Path, resume: Option<&Path>, more: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "--data",
        &format!("kitti:{}", data.display()),
        "--crop",
        "64x128",
        "--steps",
        &STEPS.to_string(),
        "--checkpoint-every",
        "1",
        "--keep-checkpoints",
        "3",
        "--validate-every",
        "4",
        "--val-pairs",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]
    .map(String::from)
    .to_vec();
    a.extend(more.iter().map(|s| s.to_string()));
    if let Some(r) = resume {
        a.extend(["--resume".into(), r.to_str().unwrap().into()]);
    }
    a
}

/// Every tensor of a checkpoint (model and Adam moments) by name, as bits.
fn tensor_bits(path: &Path) -> Vec<(String, Vec<u64>)> {
    let c = Checkpoint::read(path).unwrap();
    let mut names: Vec<String> = c.names().map(String::from).collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let bits = c
                .tensor(&n)
                .unwrap()
                .to_vec_f64()
                .iter()
                .map(|v| v.to_bits())
                .collect();
            (n, bits)
        })
        .collect()
}

/// Each checkpoint present loads the way `train --resume` loads it.
fn assert_all_load(out: &Path) -> Vec<u64> {
    let cfg = TrainConfig::default();
    let mut steps = Vec::new();
    for (step, path) in checkpoints::list(out) {
        let model = DispSegNet::new(cfg.model_config(), 1).unwrap();
        let mut adam = Adam::new(model.named_params(), cfg.lr);
        let got = checkpoints::resume(&path, &model, &mut adam, &cfg)
            .unwrap_or_else(|e| panic!("{} does not load after a kill: {e:#}", path.display()));
        assert_eq!(got.step, step, "{}", path.display());
        steps.push(step);
    }
    steps
}

/// The log's records; a last line without its newline may be cut short.
fn read_log(out: &Path) -> Vec<Record> {
    let Ok(text) = std::fs::read_to_string(out.join("log.jsonl")) else {
        return Vec::new();
    };
    let lines: Vec<&str> = text.split_terminator('\n').collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        match serde_json::from_str::<Record>(line) {
            Ok(r) => out.push(r),
            Err(e) => assert!(
                i + 1 == lines.len() && !text.ends_with('\n'),
                "log line {} does not parse: {e}: {line}",
                i + 1
            ),
        }
    }
    out
}

/// What must agree between the runs: each step's losses, each validation.
fn comparable(records: &[Record]) -> Vec<String> {
    records
        .iter()
        .map(|r| match r {
            Record::Step(s) => format!("step {} {:?} {:?} {}", s.step, s.loss, s.terms, s.lr),
            Record::Validation(v) => format!(
                "validation {} {} {:?} {:?} {:?} {:?}",
                v.validation_step, v.pairs, v.d1_all, v.d1_noc, v.epe, v.miou
            ),
            Record::Resources(r) => format!("resources {}", r.resources_step),
        })
        .collect()
}

fn partial_saves(out: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(out.join("checkpoints"))
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.to_string_lossy().contains(".tmp-"))
                .collect()
        })
        .unwrap_or_default()
}

/// One kill: the checkpoint step it resumed from, the step it waited
/// for, how long after that step's checkpoint it landed, the newest
/// checkpoint it left, and how many temporary files of interrupted saves
/// lay beside them.
#[derive(Debug)]
#[allow(dead_code)] // read through Debug, in the test's output
struct Kill {
    from_step: u64,
    target_step: u64,
    after_ms: u64,
    newest_after: u64,
    partial_saves: usize,
}

fn newest_step(out: &Path) -> u64 {
    checkpoints::list(out).pop().map_or(0, |(s, _)| s)
}

/// Train `STEPS` steps straight, then again with `KILLS` kills, and
/// compare the two.
/// Returns how many steps of the uninterrupted run were skipped with a NaN
/// loss.
fn killed_run_resumes_to_the_uninterrupted_one(name: &str, more: &[&str]) -> usize {
    let dir = temp_dir(name);
    let data = tiny_kitti(&dir.join("data"), 5, 64, 128);
    let straight = dir.join("straight");
    let o = Command::new(exe("train"))
        .args(args(&data, &straight, None, more))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let last = format!("checkpoints/step-{STEPS:07}.safetensors");
    let expected = tensor_bits(&straight.join(&last));
    let records = read_log(&straight);
    let expected_log = comparable(&records);
    // One step's time as the log has it (start-up and validations apart).
    let step_secs: Vec<f64> = records
        .iter()
        .filter_map(|r| match r {
            Record::Step(s) => Some(s.seconds),
            _ => None,
        })
        .collect();
    let step_ms = 1e3 * step_secs.iter().sum::<f64>() / step_secs.len() as f64;
    let skipped = records
        .iter()
        .filter(|r| matches!(r, Record::Step(s) if s.skipped && s.loss.is_nan()))
        .count();
    eprintln!("{name}: {skipped} steps skipped with a NaN loss");

    let killed = dir.join("killed");
    let mut moments = Moments(SEED);
    let mut kills = Vec::new();
    loop {
        assert!(kills.len() <= KILLS, "no end after {} kills", kills.len());
        let done = newest_step(&killed);
        let newest = checkpoints::list(&killed).pop().map(|(_, p)| p);
        let mut child = Command::new(exe("train"))
            .args(args(&data, &killed, newest.as_deref(), more))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        if kills.len() < KILLS {
            // Wait for a checkpoint drawn from an even share of the steps
            // left (so every kill has steps to land in, two at least after
            // it), then a drawn part of one step's time: the kill lands
            // anywhere in a step, its save included.
            let room = (STEPS - 2).saturating_sub(done);
            let share = room / (KILLS - kills.len()) as u64;
            let target = (done + 1 + (moments.unit() * share as f64) as u64).min(STEPS - 1);
            let after_ms = (moments.unit() * 0.8 * step_ms) as u64;
            while newest_step(&killed) < target && child.try_wait().unwrap().is_none() {
                std::thread::sleep(Duration::from_millis(2));
            }
            std::thread::sleep(Duration::from_millis(after_ms));
            assert!(
                child.try_wait().unwrap().is_none(),
                "the run ended before the kill after step {target} (+{after_ms} ms) landed"
            );
            child.kill().unwrap(); // SIGKILL
            child.wait().unwrap();
            let present = assert_all_load(&killed);
            read_log(&killed);
            kills.push(Kill {
                from_step: done,
                target_step: target,
                after_ms,
                newest_after: present.last().copied().unwrap_or(0),
                partial_saves: partial_saves(&killed).len(),
            });
            continue;
        }
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        break;
    }
    eprintln!("{name}: one step {step_ms:.0} ms; kills: {kills:#?}");
    assert_eq!(kills.len(), KILLS);

    assert!(
        tensor_bits(&killed.join(&last)) == expected,
        "weights or Adam state differ from the uninterrupted run's"
    );
    assert_eq!(comparable(&read_log(&killed)), expected_log);
    assert!(killed.join("summary.json").is_file());
    assert!(
        partial_saves(&killed).is_empty(),
        "{:?}",
        partial_saves(&killed)
    );
    let _ = std::fs::remove_dir_all(&dir);
    skipped
}

#[test]
fn killed_runs_resume_to_the_weights_of_an_uninterrupted_run() {
    assert_eq!(killed_run_resumes_to_the_uninterrupted_one("kill", &[]), 0);
}

/// A run that met a numeric fault: from step 2 on every loss is NaN and
/// every batch skipped, and its log (NaN losses) must read back on resume.
#[test]
fn killed_runs_that_skip_nonfinite_steps_resume_too() {
    let skipped = killed_run_resumes_to_the_uninterrupted_one(
        "kill-skip",
        &["--lr", "1e30", "--skip-nonfinite"],
    );
    // Step 1 at a finite loss; every later one NaN, skipped.
    assert_eq!(skipped, STEPS as usize - 1);
}

//! A short run of the long-run check (README, "Long runs"): `train
//! --log-resources` logs resident memory and open file descriptors; over 30
//! steps with checkpoints and validations every 5, the descriptors must not
//! grow and resident memory must stay steady after warm-up.

mod support;

use dispsegnet::train::log::Record;
use dispsegnet::train::resources::ResourceRecord;
use support::{run, stderr, temp_dir, tiny_kitti};

#[cfg(target_os = "linux")]
#[test]
fn descriptors_and_memory_stay_steady() {
    let dir = temp_dir("resources");
    let data = tiny_kitti(&dir.join("data"), 5, 64, 128);
    let out = dir.join("run");
    let o = run(
        "train",
        &[
            "--data",
            &format!("kitti:{}", data.display()),
            "--crop",
            "64x128",
            "--steps",
            "30",
            "--checkpoint-every",
            "5",
            "--validate-every",
            "5",
            "--val-pairs",
            "1",
            "--log-resources",
            "5",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let log = std::fs::read_to_string(out.join("log.jsonl")).unwrap();
    let readings: Vec<ResourceRecord> = log
        .lines()
        .filter_map(|l| match serde_json::from_str(l).unwrap() {
            Record::Resources(r) => Some(r),
            _ => None,
        })
        .collect();
    let steps: Vec<u64> = readings.iter().map(|r| r.resources_step).collect();
    assert_eq!(steps, [5, 10, 15, 20, 25, 30]);
    let fds: Vec<usize> = readings.iter().map(|r| r.open_fds.unwrap()).collect();
    let rss: Vec<f64> = readings.iter().map(|r| r.rss_mb.unwrap()).collect();
    eprintln!("open fds {fds:?}, RSS MiB {rss:?}");
    // A loader thread may hold one file open for a moment while a reading
    // is taken; a leak per checkpoint or validation would add five.
    let (lo, hi) = (fds.iter().min().unwrap(), fds.iter().max().unwrap());
    assert!(hi - lo <= 1, "open descriptors grew: {fds:?}");
    // Warm-up is over by step 10 (one validation and checkpoint done).
    let growth = rss[5] - rss[1];
    assert!(
        growth <= 16.0_f64.max(0.1 * rss[1]),
        "resident memory grew by {growth:.1} MiB from step 10 to step 30: {rss:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

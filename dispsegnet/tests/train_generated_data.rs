//! The generated data set is made once and reused, but only when its
//! marker says this build's generator made it with these settings: the
//! same flags give other scenes under another generator.

use std::path::Path;

use dispsegnet::train::{data_root, TrainConfig};

fn small(dir: &Path) -> TrainConfig {
    TrainConfig {
        synth_dir: dir.to_path_buf(),
        synth_count: 5,
        synth_size: (64, 128),
        crop: (64, 128),
        ..TrainConfig::default()
    }
}

/// What an older build left in the folder its name gave: a pair that is no
/// PNG of this generator's, and an empty marker. Returns the pair's path.
fn older_set(set: &Path) -> std::path::PathBuf {
    let left = set.join("training/image_2/000000_10.png");
    std::fs::create_dir_all(left.parent().unwrap()).unwrap();
    std::fs::write(&left, b"a pair of another generator").unwrap();
    std::fs::write(set.join("COMPLETE"), b"").unwrap();
    left
}

#[test]
fn a_set_an_older_generator_left_is_left_alone_and_made_beside_it() {
    let root = std::env::temp_dir().join(format!("dsn-generated-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let cfg = small(&root);
    // A process of the older build may still be reading it.
    let old = root.join("synthetic-64x128-n5-seed0");
    let old_left = older_set(&old);

    let made = data_root(&cfg, true).unwrap();
    assert_ne!(
        made,
        old.join("training"),
        "made again in the older set's folder"
    );
    assert_eq!(
        std::fs::read(&old_left).unwrap(),
        b"a pair of another generator",
        "the older set was rewritten"
    );
    assert_eq!(std::fs::read(old.join("COMPLETE")).unwrap(), b"");
    let left = made.join("image_2/000000_10.png");
    assert!(std::fs::read(&left).unwrap().starts_with(b"\x89PNG"));
    let marker = std::fs::read_to_string(made.parent().unwrap().join("COMPLETE")).unwrap();
    assert!(marker.contains("\"generator\""), "marker: {marker:?}");

    // This build's set is reused as it is.
    std::fs::write(&left, b"kept").unwrap();
    assert_eq!(data_root(&cfg, true).unwrap(), made);
    assert_eq!(std::fs::read(&left).unwrap(), b"kept");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn processes_that_find_no_set_at_once_all_get_it() {
    let root = std::env::temp_dir().join(format!("dsn-generated-race-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let cfg = small(&root);
    older_set(&root.join("synthetic-64x128-n5-seed0"));
    let start = std::sync::Barrier::new(4);
    let got: Vec<Result<std::path::PathBuf, String>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    start.wait();
                    data_root(&cfg, true).map_err(|e| format!("{e:#}"))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let first = got[0].clone().unwrap();
    for g in &got {
        assert_eq!(g.as_ref(), Ok(&first));
    }
    assert!(std::fs::read(first.join("image_2/000000_10.png"))
        .unwrap()
        .starts_with(b"\x89PNG"));
    std::fs::remove_dir_all(&root).unwrap();
}

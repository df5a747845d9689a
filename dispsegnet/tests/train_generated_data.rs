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

#[test]
fn a_set_an_older_generator_left_is_made_again() {
    let root = std::env::temp_dir().join(format!("dsn-generated-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let cfg = small(&root);
    let set = root.join("synthetic-64x128-n5-seed0");
    // What an older build left: its pairs, and an empty marker.
    let left = set.join("training/image_2/000000_10.png");
    std::fs::create_dir_all(left.parent().unwrap()).unwrap();
    std::fs::write(&left, b"a pair of another generator").unwrap();
    std::fs::write(set.join("COMPLETE"), b"").unwrap();

    assert_eq!(data_root(&cfg, true).unwrap(), set.join("training"));
    let png = std::fs::read(&left).unwrap();
    assert!(
        png.starts_with(b"\x89PNG"),
        "the older generator's set was reused: {:?}",
        String::from_utf8_lossy(&png)
    );
    let marker = std::fs::read_to_string(set.join("COMPLETE")).unwrap();
    assert!(marker.contains("\"generator\""), "marker: {marker:?}");

    // This build's set is reused as it is.
    std::fs::write(&left, b"kept").unwrap();
    data_root(&cfg, true).unwrap();
    assert_eq!(std::fs::read(&left).unwrap(), b"kept");
    std::fs::remove_dir_all(&root).unwrap();
}

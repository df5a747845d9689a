//! The scene set's seed and the initialisation's seed move separately.

use layers::Module;

use super::{initial_model, open_data, TrainConfig};

fn config(dir: &std::path::Path, seed: u64, data_seed: Option<u64>) -> TrainConfig {
    TrainConfig {
        synth_dir: dir.to_path_buf(),
        synth_count: 5,
        synth_size: (64, 128),
        crop: (64, 128),
        seed,
        data_seed,
        ..TrainConfig::default()
    }
}

/// The left image of the first training pair.
fn first_pair(cfg: &TrainConfig) -> Vec<f32> {
    let (train, _) = open_data(cfg, true).unwrap();
    train.get(0).unwrap().left
}

fn initial_weights(cfg: &TrainConfig) -> Vec<f64> {
    let model = initial_model(cfg).unwrap();
    let mut all = Vec::new();
    model.visit_params("", &mut |_, p| all.extend(p.value().to_vec_f64()));
    all
}

#[test]
fn scenes_and_initialisation_have_their_own_seeds() {
    let dir = std::env::temp_dir().join(format!("dispsegnet-seed-split-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let base = config(&dir, 0, None);
    // Scenes held (seed 0), initialisation moved: same data, other weights.
    let init_moved = config(&dir, 1, Some(0));
    assert_eq!(first_pair(&base), first_pair(&init_moved));
    assert_ne!(initial_weights(&base), initial_weights(&init_moved));
    // Initialisation held, scenes moved: other data, same weights.
    let scenes_moved = config(&dir, 0, Some(1));
    assert_ne!(first_pair(&base), first_pair(&scenes_moved));
    assert_eq!(initial_weights(&base), initial_weights(&scenes_moved));
    // One seed alone moves both, as before the split.
    let both = config(&dir, 1, None);
    assert_eq!(first_pair(&both), first_pair(&scenes_moved));
    assert_eq!(initial_weights(&both), initial_weights(&init_moved));
    let _ = std::fs::remove_dir_all(&dir);
}

//! The network's parameter and buffer names and shapes are exactly those
//! of tests/spec/params-<preset>.txt, in the same order.

use dispsegnet::model::{DispSegNet, ModelConfig, Preset};
use layers::Module;

type Listing = Vec<(String, Vec<usize>)>;

/// The spec's list, split into parameters and running statistics.
fn spec_list(preset: Preset) -> (Listing, Listing) {
    let path = format!(
        "{}/../tests/spec/params-{}.txt",
        env!("CARGO_MANIFEST_DIR"),
        preset.name()
    );
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut params = Vec::new();
    let mut buffers = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let (name, shape) = line
            .split_once(' ')
            .unwrap_or_else(|| panic!("{path}: bad line '{line}'"));
        let shape: Vec<usize> = shape
            .trim()
            .trim_start_matches('[')
            .trim_end_matches(']')
            .split(',')
            .map(|d| {
                d.trim()
                    .parse()
                    .unwrap_or_else(|_| panic!("{path}: bad shape in '{line}'"))
            })
            .collect();
        if name.ends_with(".running_mean") || name.ends_with(".running_var") {
            buffers.push((name.to_string(), shape));
        } else {
            params.push((name.to_string(), shape));
        }
    }
    (params, buffers)
}

fn model_list(model: &DispSegNet) -> (Listing, Listing) {
    let params = model
        .named_params()
        .into_iter()
        .map(|(n, p)| (n, p.shape()))
        .collect();
    let buffers = model
        .named_buffers()
        .into_iter()
        .map(|(n, b)| (n, b.get().shape().to_vec()))
        .collect();
    (params, buffers)
}

fn first_difference(got: &Listing, want: &Listing) -> String {
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        if g != w {
            return format!("entry {i}: got {g:?}, spec says {w:?}");
        }
    }
    format!("got {} entries, spec lists {}", got.len(), want.len())
}

fn check(preset: Preset, trainable: usize) {
    let model = DispSegNet::preset(preset, 0);
    let (params, buffers) = model_list(&model);
    let (want_params, want_buffers) = spec_list(preset);
    assert!(
        params == want_params,
        "{preset} parameters: {}",
        first_difference(&params, &want_params)
    );
    assert!(
        buffers == want_buffers,
        "{preset} buffers: {}",
        first_difference(&buffers, &want_buffers)
    );
    assert_eq!(model.num_params(), trainable, "{preset}: trainable values");
}

#[test]
fn tiny_matches_the_spec_list() {
    check(Preset::Tiny, 304_109);
}

#[test]
fn paper_matches_the_spec_list() {
    check(Preset::Paper, 30_440_021);
}

#[test]
fn without_refinement_there_are_no_refine_parameters() {
    let cfg = ModelConfig {
        refine: false,
        ..ModelConfig::tiny()
    };
    let model = DispSegNet::new(cfg, 0).unwrap();
    let (params, buffers) = model_list(&model);
    assert!(params
        .iter()
        .chain(&buffers)
        .all(|(n, _)| !n.starts_with("refine.")));
    let (want, _) = spec_list(Preset::Tiny);
    let kept: Listing = want
        .into_iter()
        .filter(|(n, _)| !n.starts_with("refine."))
        .collect();
    assert_eq!(params, kept);
}

#[test]
fn bad_configs_are_refused_with_the_field_named() {
    let cfg = ModelConfig {
        maxdisp: 100,
        ..ModelConfig::tiny()
    };
    let err = DispSegNet::new(cfg, 0)
        .err()
        .expect("maxdisp 100 is refused");
    assert!(err.to_string().contains("maxdisp 100"), "{err}");
    let cfg = ModelConfig {
        blocks: [1, 0, 1, 1],
        ..ModelConfig::tiny()
    };
    let err = DispSegNet::new(cfg, 0)
        .err()
        .expect("an empty layer2 is refused");
    assert!(err.to_string().contains("layer2"), "{err}");
    assert!("huge"
        .parse::<Preset>()
        .unwrap_err()
        .to_string()
        .contains("huge"));
}

#[test]
fn the_seed_decides_the_initialisation() {
    let a = DispSegNet::preset(Preset::Tiny, 1).state_dict();
    let b = DispSegNet::preset(Preset::Tiny, 1).state_dict();
    let c = DispSegNet::preset(Preset::Tiny, 2).state_dict();
    let same = |x: &std::collections::BTreeMap<String, tensor::Tensor>,
                y: &std::collections::BTreeMap<String, tensor::Tensor>| {
        x.iter().all(|(k, v)| v.to_vec_f64() == y[k].to_vec_f64())
    };
    assert!(same(&a, &b));
    assert!(!same(&a, &c));
}

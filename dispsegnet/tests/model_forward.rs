//! The forward pass: output shapes at any input size, padding and cropping,
//! batch independence in evaluation, and the no-refinement ablation.

use autograd::{no_grad, Var};
use dispsegnet::model::{DispSegNet, ModelConfig, Outputs, Preset};
use layers::Module;
use tensor::{DType, PadMode, Rng, Tensor};

fn image(n: usize, h: usize, w: usize, seed: u64) -> Tensor {
    Tensor::rand_uniform(&[n, 3, h, w], -1.0, 1.0, DType::F32, &mut Rng::new(seed))
}

fn eval_forward(model: &DispSegNet, l: &Tensor, r: &Tensor) -> Outputs {
    model.eval();
    no_grad(|| model.forward(&Var::constant(l.clone()), &Var::constant(r.clone())))
}

fn all_outputs(o: &Outputs) -> Vec<(&'static str, Tensor)> {
    let mut v = Vec::new();
    for vo in [&o.left, &o.right] {
        v.push(("disp_init", vo.disp_init.value()));
        v.push(("disp", vo.disp.value()));
        v.push(("logits", vo.logits.value()));
        v.push(("embedding", vo.embedding.value()));
    }
    v
}

#[test]
fn any_size_is_padded_and_cropped_back() {
    let model = DispSegNet::preset(Preset::Tiny, 3);
    let (l, r) = (image(1, 40, 70, 1), image(1, 40, 70, 2));
    let o = eval_forward(&model, &l, &r);
    for (name, t) in all_outputs(&o) {
        let c = match name {
            "logits" => 19,
            "embedding" => 8,
            _ => 1,
        };
        assert_eq!(t.shape(), &[1, c, 40, 70], "{name}");
        assert!(
            t.to_vec_f64().iter().all(|v| v.is_finite()),
            "{name} is finite"
        );
    }
    // The same as running the network on the replicate-padded 64×128 pair
    // and cropping.
    let pad = |t: &Tensor| t.pad(&[(0, 0), (0, 0), (0, 24), (0, 58)], PadMode::Replicate);
    let big = eval_forward(&model, &pad(&l), &pad(&r));
    for ((name, a), (_, b)) in all_outputs(&o).into_iter().zip(all_outputs(&big)) {
        let b = b.narrow(2, 0, 40).narrow(3, 0, 70);
        assert_eq!(a.to_vec_f64(), b.to_vec_f64(), "{name}");
    }
}

#[test]
fn evaluation_treats_each_batch_item_alone() {
    let model = DispSegNet::preset(Preset::Tiny, 4);
    let (l, r) = (image(2, 64, 64, 5), image(2, 64, 64, 6));
    let both = eval_forward(&model, &l, &r);
    let second = eval_forward(&model, &l.narrow(0, 1, 1), &r.narrow(0, 1, 1));
    for ((name, a), (_, b)) in all_outputs(&both).into_iter().zip(all_outputs(&second)) {
        let a = a.narrow(0, 1, 1);
        let err = a
            .to_vec_f64()
            .iter()
            .zip(b.to_vec_f64())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-4, "{name}: batch item 1 differs by {err}");
    }
}

#[test]
fn disparities_stay_within_the_range() {
    // A soft argmin over d = 0..maxdisp−1 lies in [0, maxdisp − 1].
    let model = DispSegNet::preset(Preset::Tiny, 7);
    let o = eval_forward(&model, &image(1, 64, 128, 8), &image(1, 64, 128, 9));
    for v in [&o.left.disp_init, &o.right.disp_init] {
        assert!(v
            .value()
            .to_vec_f64()
            .iter()
            .all(|&d| (0.0..=63.0).contains(&d)));
    }
}

#[test]
fn without_refinement_the_disparity_is_the_initial_one() {
    let cfg = ModelConfig {
        refine: false,
        ..ModelConfig::tiny()
    };
    let model = DispSegNet::new(cfg, 0).unwrap();
    let o = eval_forward(&model, &image(1, 64, 64, 1), &image(1, 64, 64, 2));
    assert_eq!(
        o.left.disp.value().to_vec_f64(),
        o.left.disp_init.value().to_vec_f64()
    );
    assert_eq!(
        o.right.disp.value().to_vec_f64(),
        o.right.disp_init.value().to_vec_f64()
    );
}

#[test]
fn training_mode_updates_running_statistics_once_per_call() {
    // The trunk sees both views in one batch-norm call; the cost network
    // one call per view. After one forward pass the stem's running mean is
    // 0.1 × the batch mean of its convolution over the stacked views.
    // (64×128 is the smallest batch-1 input that trains: at 64×64 the
    // cost network's coarsest level holds one value per channel, which
    // batch statistics cannot use, as in PyTorch.)
    let model = DispSegNet::preset(Preset::Tiny, 5);
    model.train();
    let (l, r) = (image(1, 64, 128, 11), image(1, 64, 128, 12));
    let (lv, rv) = (Var::constant(l.clone()), Var::constant(r.clone()));
    let stem = &model.trunk.stem.conv.weight;
    let both = Var::cat(&[&lv, &rv], 0);
    let conv = no_grad(|| both.conv2d(stem, None, [2, 2], [3, 3], [1, 1]).value());
    let _ = model.forward(&lv, &rv);
    let want = conv.mean(&[0, 2, 3], false).mul_scalar(0.1).to_vec_f64();
    let got = model.trunk.stem.bn.running_mean.get().to_vec_f64();
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() < 1e-5, "stem running mean {g}, expected {w}");
    }
}

//! Inference folds each batch-norm into the convolution before it (under
//! `no_grad`, evaluation mode): the folded network must give the outputs of
//! the unfolded one, and follow a change of weights or statistics.

use autograd::{no_grad, Var};
use dispsegnet::model::{DispSegNet, Outputs, Preset};
use layers::Module;
use tensor::{DType, Rng, Tensor};

fn pair(rng: &mut Rng) -> (Var, Var) {
    let t = |rng: &mut Rng| Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F64, rng);
    (Var::constant(t(rng)), Var::constant(t(rng)))
}

fn views(o: &Outputs) -> Vec<(&'static str, Tensor)> {
    let mut v = Vec::new();
    for (side, o) in [("left", &o.left), ("right", &o.right)] {
        v.push((side, o.disp_init.value()));
        v.push((side, o.disp.value()));
        v.push((side, o.logits.value()));
        v.push((side, o.embedding.value()));
    }
    v
}

/// Largest difference relative to the largest value, over every output.
fn max_rel_diff(a: &Outputs, b: &Outputs) -> f64 {
    views(a)
        .iter()
        .zip(views(b))
        .map(|((_, x), (_, y))| {
            let (x, y) = (x.to_vec_f64(), y.to_vec_f64());
            let scale = y.iter().fold(1e-12_f64, |m, v| m.max(v.abs()));
            x.iter()
                .zip(&y)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
                / scale
        })
        .fold(0.0, f64::max)
}

#[test]
fn folded_inference_equals_the_unfolded_network_and_follows_weight_changes() {
    let model = DispSegNet::preset(Preset::Tiny, 3);
    model.to_dtype(DType::F64);
    // Statistics other than the initial 0 and 1, so folding changes weights.
    let mut rng = Rng::new(9);
    for (name, b) in model.named_buffers() {
        let lo = if name.ends_with("running_var") {
            0.5
        } else {
            -0.5
        };
        b.set(Tensor::rand_uniform(
            b.get().shape(),
            lo,
            lo + 1.0,
            DType::F64,
            &mut rng,
        ));
    }
    model.eval();
    let (l, r) = pair(&mut rng);
    let unfolded = model.forward(&l, &r); // gradients enabled: no folding
    let folded = no_grad(|| model.forward(&l, &r));
    let err = max_rel_diff(&folded, &unfolded);
    assert!(
        err < 1e-12,
        "folded outputs differ from the unfolded ones by {err:e}"
    );

    // A weight change must reach the folded path (its cache is stale).
    let (name, w) = &model.named_params()[0];
    w.set_value(w.value().mul_scalar(1.5));
    let unfolded = model.forward(&l, &r);
    let folded = no_grad(|| model.forward(&l, &r));
    let err = max_rel_diff(&folded, &unfolded);
    assert!(
        err < 1e-12,
        "after changing {name}: folded outputs differ by {err:e}"
    );
}

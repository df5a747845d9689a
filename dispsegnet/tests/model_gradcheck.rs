//! Float64 fast-mode gradient checks of the whole tiny model's loss, with
//! respect to every parameter (in training mode) and to every output.

use autograd::GradcheckOptions;
use dispsegnet::audit::{audit_outputs, audit_params, OUTPUT_NAMES};
use dispsegnet::loss::{Loss, LossInputs};
use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::Error;
use layers::Module;
use tensor::{DType, Rng, Tensor};

fn inputs(h: usize, w: usize) -> LossInputs {
    let mut rng = Rng::new(17);
    let img = |rng: &mut Rng| Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F64, rng);
    let left = img(&mut rng);
    let right = img(&mut rng);
    let labels: Vec<f64> = (0..h * w)
        .map(|_| {
            let c = rng.below(21);
            if c >= 19 {
                255.0
            } else {
                c as f64
            }
        })
        .collect();
    LossInputs {
        left,
        right,
        labels: Some(Tensor::from_vec(labels, &[1, h, w])),
    }
}

fn tiny_f64(seed: u64) -> DispSegNet {
    let model = DispSegNet::preset(Preset::Tiny, seed);
    model.to_dtype(DType::F64);
    model.train();
    model
}

#[test]
fn whole_loss_wrt_every_parameter() {
    let model = tiny_f64(1);
    let names: Vec<String> = model.named_params().into_iter().map(|(n, _)| n).collect();
    let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    let before = model.state_dict();
    let r = audit_params(&model, &inputs(64, 128), &Loss::paper(), &refs, &tight());
    assert!(r.is_ok(), "{}", r.unwrap_err());
    // The audit puts parameters and running statistics back.
    let after = model.state_dict();
    assert!(before
        .iter()
        .all(|(k, v)| v.to_vec_f64() == after[k].to_vec_f64()));
}

/// The audits' tolerance: far tighter than PyTorch's defaults (atol 1e-5
/// against projections of ~5e-4 would pass a gradient off by 2 %); the two
/// derivatives agree to about 1e-9 relative here.
fn tight() -> GradcheckOptions {
    GradcheckOptions {
        atol: 1e-9,
        rtol: 1e-6,
        projections: 3,
        ..GradcheckOptions::fast()
    }
}

#[test]
fn whole_loss_wrt_every_output() {
    let model = tiny_f64(2);
    let r = audit_outputs(
        &model,
        &inputs(64, 128),
        &Loss::paper(),
        &OUTPUT_NAMES,
        &tight(),
    );
    assert!(r.is_ok(), "{}", r.unwrap_err());
}

#[test]
fn audit_refuses_what_it_cannot_check() {
    let model = tiny_f64(3);
    let x = inputs(64, 128);
    let w = Loss::paper();
    let opts = GradcheckOptions::fast();
    assert!(matches!(
        audit_params(&model, &x, &w, &["trunk.nothing"], &opts),
        Err(Error::AuditUnknownName(n)) if n == "trunk.nothing"
    ));
    assert!(matches!(
        audit_outputs(&model, &x, &w, &["disp.middle"], &opts),
        Err(Error::AuditUnknownName(_))
    ));
    assert!(matches!(
        audit_params(&model, &x, &w, &[], &opts),
        Err(Error::AuditEmpty)
    ));
    model.to_dtype(DType::F32);
    assert!(matches!(
        audit_params(&model, &x, &w, &["seg.classifier.bias"], &opts),
        Err(Error::AuditNotFloat64(..))
    ));
}

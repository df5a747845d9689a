//! Float64 fast-mode gradient checks of the whole tiny model's loss, with
//! respect to every parameter (in training mode, each its own input of the
//! check), and of every loss term into the outputs it reads.

use autograd::GradcheckOptions;
use dispsegnet::audit::{audit_params, audit_terms};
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
fn whole_loss_wrt_the_refinement_and_segmentation_parameters() {
    let model = tiny_f64(1);
    // The refinement network and the segmentation head: every parameter of
    // the whole model is `audit`'s job (a minute or two).
    let names: Vec<String> = model
        .named_params()
        .into_iter()
        .map(|(n, _)| n)
        .filter(|n| n.starts_with("refine.") || n.starts_with("seg."))
        .collect();
    let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    let before = model.state_dict();
    let check = audit_params(&model, &inputs(64, 128), &Loss::paper(), &refs, &tight()).unwrap();
    assert!(check.passed(), "{check}");
    assert_eq!(check.report.inputs.len(), names.len());
    assert!(check.report.inputs.iter().all(|i| i.checked == 3));
    // The audit puts parameters and running statistics back.
    let after = model.state_dict();
    assert!(before
        .iter()
        .all(|(k, v)| v.to_vec_f64() == after[k].to_vec_f64()));
}

/// The `audit` program's check: fast mode (three projections per input)
/// by the strict, scale-free rule (PyTorch's atol 1e-5 against
/// projections of ~5e-4 would pass a gradient off by 2 %).
fn tight() -> GradcheckOptions {
    GradcheckOptions::fast()
}

#[test]
fn every_term_into_the_outputs_it_reads() {
    let model = tiny_f64(2);
    let checks = audit_terms(&model, &inputs(64, 128), &Loss::paper(), &tight()).unwrap();
    assert_eq!(checks.len(), 14);
    for c in &checks {
        assert!(c.passed(), "{c}");
    }
    // What each term reads, found from the term itself.
    let reads = |term: &str| -> Vec<String> {
        let c = checks
            .iter()
            .find(|c| c.function == format!("term {term}"))
            .unwrap();
        c.report.inputs.iter().map(|i| i.name.clone()).collect()
    };
    assert_eq!(reads("init.photometric.left"), ["disp_init.left"]);
    assert_eq!(reads("ref.consistency.right"), ["disp.left", "disp.right"]);
    assert_eq!(
        reads("ref.smoothness.left"),
        ["disp.left", "embedding_lo.left"]
    );
    assert_eq!(reads("segmentation.right"), ["disp.left", "logits.right"]);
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
        audit_terms(&model, &x, &Loss::default(), &opts),
        Err(Error::AuditEmpty)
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

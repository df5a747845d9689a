//! The occlusion-aware photometric loss (`train --occlusion-mask`): its
//! mask on hand-made disparities, that it is the SPEC's L_p when nothing
//! is masked, that masked pixels do not count, and a float64 gradcheck
//! through the warp into the disparity.

use autograd::{gradcheck, GradcheckOptions, Var};
use dispsegnet::loss::{masked_photometric, occlusion_mask, photometric};
use tensor::{DType, Rng, Tensor};

fn rand(shape: &[usize], lo: f64, hi: f64, seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, lo, hi, DType::F64, &mut Rng::new(seed))
}

fn filled(v: f64, h: usize, w: usize) -> Tensor {
    Tensor::from_vec(vec![v; h * w], &[1, 1, h, w])
}

#[test]
fn the_mask_drops_matches_outside_the_view_and_failed_checks() {
    let (h, w) = (2, 10);
    let d = filled(2.0, h, w);
    // Left view: x − 2 < 0 for x = 0, 1; the right view: x + 2 > 9 for x = 8, 9.
    let left = occlusion_mask(&d, &d, -1.0, 1.0).to_vec_f64();
    let right = occlusion_mask(&d, &d, 1.0, 1.0).to_vec_f64();
    for x in 0..w {
        assert_eq!(left[x], f64::from(x >= 2), "left x {x}");
        assert_eq!(right[x], f64::from(x <= 7), "right x {x}");
    }
    // One left pixel at 5 px sees the right disparity 2 at x − 5: it fails
    // the check at 1 px and 2.9 px, passes at 3 px.
    let mut v = vec![2.0; h * w];
    v[w + 6] = 5.0;
    let d5 = Tensor::from_vec(v, &[1, 1, h, w]);
    for (threshold, kept) in [(1.0, 0.0), (2.9, 0.0), (3.0, 1.0)] {
        let m = occlusion_mask(&d5, &d, -1.0, threshold).to_vec_f64();
        assert_eq!(m[w + 6], kept, "threshold {threshold}");
        assert_eq!(m[w + 7], 1.0);
    }
}

#[test]
fn with_nothing_masked_it_is_the_photometric_loss() {
    let (a, b) = (
        rand(&[1, 3, 6, 9], -1.0, 1.0, 1),
        rand(&[1, 3, 6, 9], -1.0, 1.0, 2),
    );
    let (va, vb) = (Var::constant(a), Var::constant(b));
    let full = photometric(&va, &vb).value().item();
    let masked = masked_photometric(&va, &vb, &filled(1.0, 6, 9))
        .value()
        .item();
    assert!((full - masked).abs() < 1e-12, "{full} vs {masked}");
}

#[test]
fn masked_pixels_do_not_count() {
    // Two images that differ only in a hole in the middle, masked: 0 is
    // left only if every SSIM window touching the hole is dropped (the
    // 3×3 erosion) and every horizontal and vertical difference with one
    // end in it (the products of neighbouring mask values): the mask is 1
    // left of and above the hole, where a difference or window reaches
    // into it.
    let (h, w) = (9, 12);
    let hole = |y: usize, x: usize| (3..6).contains(&y) && (5..8).contains(&x);
    let a = rand(&[1, 3, h, w], -1.0, 1.0, 3);
    let mut bv = a.to_vec_f64();
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                if hole(y, x) {
                    bv[(c * h + y) * w + x] = -bv[(c * h + y) * w + x];
                }
            }
        }
    }
    let mv: Vec<f64> = (0..h * w).map(|i| f64::from(!hole(i / w, i % w))).collect();
    let b = Tensor::from_vec(bv, &[1, 3, h, w]);
    let mask = Tensor::from_vec(mv, &[1, 1, h, w]);
    let (va, vb) = (Var::constant(a), Var::constant(b));
    let masked = masked_photometric(&va, &vb, &mask).value().item();
    assert!(masked.abs() < 1e-12, "{masked}");
    assert!(photometric(&va, &vb).value().item() > 0.01);
}

#[test]
fn gradcheck_through_the_warp_into_the_disparity() {
    let (h, w) = (6, 10);
    let left = rand(&[1, 3, h, w], -1.0, 1.0, 4);
    let right = rand(&[1, 3, h, w], -1.0, 1.0, 5);
    // Away from integers, so the bilinear weights do not switch pixels.
    let disp = rand(&[1, 1, h, w], 0.3, 2.7, 6);
    let mask = occlusion_mask(&disp, &disp, -1.0, 1.0);
    assert!(
        mask.sum_all().item() < (h * w) as f64,
        "something is masked"
    );
    let r = gradcheck(
        |v| masked_photometric(&Var::constant(left.clone()), &v[0].warp(&v[1], -1.0), &mask),
        &[right, disp],
        &GradcheckOptions::default(),
    );
    if let Err(e) = r {
        panic!("masked photometric: {e}");
    }
}

#[test]
fn the_option_stands_for_the_photometric_terms_at_their_weights() {
    use dispsegnet::loss::{OccludedPhotometric, TableTerm};
    use dispsegnet::train::TrainConfig;
    let cfg = TrainConfig {
        occlusion_mask: true,
        ..TrainConfig::default()
    };
    let weights = cfg.loss().unwrap().weights();
    let names: Vec<&str> = weights.iter().map(|(n, _)| n).collect();
    assert!(
        !names.iter().any(|n| n.contains(".photometric.")),
        "{names:?}"
    );
    assert_eq!(names.len(), 14);
    for (name, w, table) in [
        (
            "init.occluded_photometric.left",
            0.3 * 0.8,
            TableTerm::InitPhotometric,
        ),
        (
            "ref.occluded_photometric.right",
            0.7 * 0.8,
            TableTerm::RefPhotometric,
        ),
    ] {
        assert_eq!(weights.get(name), Some(w), "{name}");
        assert_eq!(OccludedPhotometric::stands_for(name), Some(table));
    }
    assert_eq!(
        OccludedPhotometric::stands_for("ref.photometric.left"),
        None
    );
    // A run without ref.p gets no refined term.
    let init_only =
        OccludedPhotometric::standing_for(&"init.p,init.c".parse().unwrap(), &cfg.weights).unwrap();
    assert_eq!(init_only.names().count(), 2);
}

/// Each view's term of a stage on the network equals the masked loss of
/// that view against the other warped into it (left: the right image at
/// −D_L; right: the left image at +D_R), under that view's mask.
#[test]
fn on_the_network_each_view_is_its_own_masked_reconstruction() {
    use dispsegnet::loss::{LossCache, LossInputs, LossTerm, OccludedPhotometric, Stage};
    use dispsegnet::model::{DispSegNet, Preset};
    use tensor::View;
    let model = DispSegNet::preset(Preset::Tiny, 1);
    let (l, r) = (
        rand(&[1, 3, 64, 128], -1.0, 1.0, 9).to_dtype(DType::F32),
        rand(&[1, 3, 64, 128], -1.0, 1.0, 10).to_dtype(DType::F32),
    );
    let out = model.forward(&Var::constant(l.clone()), &Var::constant(r.clone()));
    let batch = LossInputs {
        left: l.clone(),
        right: r.clone(),
        labels: None,
    };
    let (dl, dr) = (&out.left.disp, &out.right.disp);
    let expect = |image: &Tensor, other: &Tensor, d: &Var, d_other: &Var, sign: f64| {
        let mask = occlusion_mask(&d.value(), &d_other.value(), sign, 2.0);
        masked_photometric(
            &Var::constant(image.clone()),
            &Var::constant(other.clone()).warp(d, sign),
            &mask,
        )
        .value()
        .item()
    };
    for (view, want) in [
        (View::Left, expect(&l, &r, dl, dr, -1.0)),
        (View::Right, expect(&r, &l, dr, dl, 1.0)),
    ] {
        let term = OccludedPhotometric::new(Stage::Refined, view);
        let got = term
            .compute(&out, &batch, &mut LossCache::default())
            .value()
            .item();
        assert!((got - want).abs() < 1e-6, "{view:?}: {got} vs {want}");
    }
    // The two views differ, so a term of one view computed as the other's
    // would show.
    let (left, right) = (expect(&l, &r, dl, dr, -1.0), expect(&r, &l, dr, dl, 1.0));
    assert!((left - right).abs() > 1e-4, "{left} vs {right}");
}

#[test]
fn on_the_network_it_masks_the_left_border() {
    use dispsegnet::loss::{
        photometric, LossCache, LossInputs, LossTerm, OccludedPhotometric, Stage,
    };
    use dispsegnet::model::{DispSegNet, Preset};
    use tensor::View;
    let model = DispSegNet::preset(Preset::Tiny, 0);
    let (l, r) = (
        rand(&[1, 3, 64, 128], -1.0, 1.0, 7),
        rand(&[1, 3, 64, 128], -1.0, 1.0, 8),
    );
    let (l, r) = (l.to_dtype(DType::F32), r.to_dtype(DType::F32));
    let out = model.forward(&Var::constant(l.clone()), &Var::constant(r.clone()));
    let batch = LossInputs {
        left: l.clone(),
        right: r.clone(),
        labels: None,
    };
    let term = OccludedPhotometric::new(Stage::Refined, View::Left);
    assert_eq!(term.name(), "ref.occluded_photometric.left");
    let mut cache = LossCache::default();
    let masked = term.compute(&out, &batch, &mut cache).value().item();
    let d = out.left.disp.value();
    let mask = occlusion_mask(&d, &out.right.disp.value(), -1.0, 2.0);
    let expect = masked_photometric(
        &Var::constant(l.clone()),
        &Var::constant(r.clone()).warp(&out.left.disp, -1.0),
        &mask,
    )
    .value()
    .item();
    assert!((masked - expect).abs() < 1e-6, "{masked} vs {expect}");
    // Column 0 of the left view has no match in the right one (D > 0).
    assert!(mask.narrow(3, 0, 1).sum_all().item() < 64.0);
    let full = photometric(
        &Var::constant(l),
        &Var::constant(r).warp(&out.left.disp, -1.0),
    );
    assert!(masked.is_finite() && (masked - full.value().item()).abs() > 1e-6);
}

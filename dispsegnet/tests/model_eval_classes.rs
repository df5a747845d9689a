//! D1 within each semantic class and on foreground and background pixels,
//! on a hand-made label map and ground truth: each figure equals the D1 of
//! its pixels counted here, and foreground and background split D1-all.

use dispsegnet::data::{DataError, Dataset, StereoSample};
use dispsegnet::evaluate::{evaluate, predict, sample_images};
use dispsegnet::model::{DispSegNet, Preset};
use layers::Module;
use tensor::{DType, Rng, Tensor};

const H: usize = 64;
const W: usize = 128;

/// One pair, with its ground truth and labels.
struct OnePair(StereoSample);

impl Dataset for OnePair {
    fn len(&self) -> usize {
        1
    }
    fn get(&self, _: usize) -> Result<StereoSample, DataError> {
        Ok(self.0.clone())
    }
    fn has_disparity(&self) -> bool {
        true
    }
    fn has_labels(&self) -> bool {
        true
    }
    fn name(&self, _: usize) -> String {
        self.0.name.clone()
    }
}

/// Bands of columns, each of one train id: road, car, person, unlabelled
/// (255), vegetation, bicycle, building.
fn label_of_column(x: usize) -> u8 {
    [0, 13, 11, 255, 8, 18, 2, 2][x / 16]
}

/// (pixels, D1 outliers) of the pixels `keep` selects, as KITTI counts
/// them: ground truth > 0, error > 3 px and > 5 % of it.
fn count(d: &[f64], gt: &[f32], labels: &[u8], keep: impl Fn(u8) -> bool) -> (u64, u64) {
    let mut n = (0, 0);
    for ((&d, &g), &l) in d.iter().zip(gt).zip(labels) {
        let g = g as f64;
        if g > 0.0 && keep(l) {
            n.0 += 1;
            let err = (d - g).abs();
            if err > 3.0 && err > 0.05 * g {
                n.1 += 1;
            }
        }
    }
    n
}

#[test]
fn per_class_and_foreground_d1_are_those_of_their_pixels() {
    let model = DispSegNet::preset(Preset::Tiny, 0);
    model.eval();
    let mut rng = Rng::new(2);
    let image = |rng: &mut Rng| {
        Tensor::rand_uniform(&[3 * H * W], -1.0, 1.0, DType::F32, rng)
            .to_vec_f64()
            .into_iter()
            .map(|v| v as f32)
            .collect::<Vec<f32>>()
    };
    let mut sample = StereoSample {
        height: H,
        width: W,
        left: image(&mut rng),
        right: image(&mut rng),
        disp_occ: None,
        disp_noc: None,
        labels: Some((0..H * W).map(|i| label_of_column(i % W)).collect()),
        name: "hand-made".into(),
    };
    // Ground truth a little off the prediction on most pixels, far off on
    // a pseudo-random third, absent on some.
    let (l, r) = sample_images(&sample, DType::F32);
    let pred = predict(&model, &l, &r).disp.to_vec_f64();
    let gt: Vec<f32> = pred
        .iter()
        .enumerate()
        .map(|(i, &d)| match (i * 7919) % 11 {
            0 => 0.0,
            1..=4 => (d + 10.0) as f32,
            _ => (d + 0.5) as f32,
        })
        .collect();
    sample.disp_occ = Some(gt.clone());
    let labels = sample.labels.clone().unwrap();
    let ds = OnePair(sample);

    let mut seen = Vec::new();
    let report = evaluate(&model, &ds, 0..1, false, |_, p| {
        seen = p.disp.to_vec_f64();
        Ok(())
    })
    .unwrap();
    let d1 = |(n, out): (u64, u64)| out as f64 / n as f64;

    // Each class present: its pixels and its D1.
    let classes: Vec<u8> = vec![0, 2, 8, 11, 13, 18];
    assert_eq!(
        report.per_class.len(),
        classes.len(),
        "{:?}",
        report.per_class
    );
    for (c, got) in classes.iter().zip(&report.per_class) {
        let want = count(&seen, &gt, &labels, |l| l == *c);
        assert_eq!(got.pixels, want.0, "class {}: pixels", got.class);
        assert_eq!(got.d1, Some(d1(want)), "class {}: D1", got.class);
    }

    // Foreground: the things (train ids 11 to 18: here person, car and
    // bicycle); background: every other pixel with ground truth,
    // unlabelled ones included.
    let thing = |l: u8| matches!(l, 11 | 13 | 18);
    let fg = count(&seen, &gt, &labels, thing);
    let bg = count(&seen, &gt, &labels, |l| !thing(l));
    assert!(
        fg.1 > 0 && bg.1 > 0 && fg.1 < fg.0 && bg.1 < bg.0,
        "{fg:?} {bg:?}"
    );
    assert_eq!(report.d1_fg, Some(d1(fg)), "D1-fg");
    assert_eq!(report.d1_bg, Some(d1(bg)), "D1-bg");
    assert_eq!(fg.0 + bg.0, report.raw.pixels, "fg + bg pixels");
    let all = report.raw.d1_all.unwrap();
    let split = (fg.1 + bg.1) as f64 / (fg.0 + bg.0) as f64;
    assert!(
        (split - all).abs() < 1e-12,
        "D1-all {all} against fg + bg {split}"
    );
}

//! Metrics on hand-made cases whose answers are worked out below.

use dispsegnet::metrics::{ConfusionMatrix, DisparityErrors, StereoMetrics, IGNORE_LABEL};
use tensor::Tensor;

fn t(v: &[f64], shape: &[usize]) -> Tensor {
    Tensor::from_vec(v.to_vec(), shape)
}

#[test]
fn disparity_errors_by_hand() {
    // gt:   10    0   100   50    4    2
    // pred: 13.5  7   104   50.5  1.5  4.5
    // err:  3.5   -   4     0.5   2.5  2.5
    // D1: err > 3 and err > 0.05·gt: 3.5 > 3 and 3.5 > 0.5 → yes;
    //     4 > 3 but 4 < 5 → no; others ≤ 3 → no. One outlier of five.
    // bad-2: 3.5, 4, 2.5, 2.5 → four of five. EPE = 13/5 = 2.6.
    // bad-1: the same four (0.5 is not); bad-4: none (4 is not > 4).
    let gt = t(&[10.0, 0.0, 100.0, 50.0, 4.0, 2.0], &[1, 1, 2, 3]);
    let pred = t(&[13.5, 7.0, 104.0, 50.5, 1.5, 4.5], &[1, 1, 2, 3]);
    let e = DisparityErrors::measure(&pred, &gt);
    assert_eq!(e.pixels, 5);
    assert_eq!(e.d1_outliers, 1);
    assert_eq!(e.bad2, 4);
    assert_eq!((e.bad1, e.bad4), (4, 0));
    assert_eq!(e.bad4(), Some(0.0));
    assert!((e.d1().unwrap() - 0.2).abs() < 1e-12);
    assert!((e.bad2().unwrap() - 0.8).abs() < 1e-12);
    assert!((e.epe().unwrap() - 2.6).abs() < 1e-12);
}

#[test]
fn disparity_errors_at_the_thresholds() {
    // err exactly 3 (gt 10) is not an outlier (strict >); err 3.01 at
    // gt 60 exceeds both 3 and 0.05·60 = 3: an outlier; err 3.5 at gt 80
    // stays below 0.05·80 = 4: not one. err exactly 2 is not bad-2.
    let gt = t(&[10.0, 60.0, 80.0, 5.0], &[4]);
    let pred = t(&[13.0, 63.01, 83.5, 7.0], &[4]);
    let e = DisparityErrors::measure(&pred, &gt);
    assert_eq!(e.d1_outliers, 1);
    assert_eq!(e.bad2, 3);
    // err 3, 3.01, 3.5, 2: all > 1, none > 4.
    assert_eq!((e.bad1, e.bad4), (4, 0));
    assert_eq!(e.bad1(), Some(1.0));
}

#[test]
fn non_finite_predictions_count_as_wrong() {
    // gt 10 everywhere; predictions NaN, +inf, −inf and one exact 10.
    // Three of four are wrong for D1 and bad-2.0 (a NaN compares false
    // with every threshold, so it must be caught before); the EPE is over
    // the one finite pixel (0) and the three others are counted apart.
    let gt = t(&[10.0; 4], &[4]);
    let pred = t(&[f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 10.0], &[4]);
    let e = DisparityErrors::measure(&pred, &gt);
    assert_eq!(e.pixels, 4);
    assert_eq!(e.non_finite, 3);
    assert_eq!(e.d1_outliers, 3);
    assert_eq!(e.bad2, 3);
    assert_eq!(e.d1(), Some(0.75));
    assert_eq!(e.bad2(), Some(0.75));
    assert_eq!((e.bad1, e.bad4), (3, 3));
    assert_eq!(e.epe(), Some(0.0));
    // Only non-finite predictions: every pixel wrong, no EPE to give.
    let all_nan = DisparityErrors::measure(&t(&[f64::NAN; 2], &[2]), &t(&[5.0; 2], &[2]));
    assert_eq!(all_nan.d1(), Some(1.0));
    assert_eq!(all_nan.epe(), None);
    // Merged over images, the counts add up.
    let mut m = StereoMetrics::default();
    m.add(&pred, &gt, Some(&gt));
    m.add(
        &t(&[11.0], &[1]),
        &t(&[10.0], &[1]),
        Some(&t(&[10.0], &[1])),
    );
    assert_eq!((m.all.non_finite, m.noc.non_finite), (3, 3));
    assert_eq!(m.all.epe(), Some(0.5));
}

#[test]
fn no_ground_truth_gives_none() {
    let e = DisparityErrors::measure(&t(&[1.0, 2.0], &[2]), &t(&[0.0, 0.0], &[2]));
    assert_eq!(e.pixels, 0);
    assert_eq!(e.d1(), None);
    assert_eq!(e.epe(), None);
}

#[test]
fn stereo_metrics_sum_pixels_over_images() {
    // Image 1: two gt pixels, one outlier (err 10). Image 2: eight gt
    // pixels, none wrong. Data-set D1 = 1/10, not the mean of 1/2 and 0.
    let mut m = StereoMetrics::default();
    m.add(&t(&[20.0, 5.0], &[2]), &t(&[10.0, 5.0], &[2]), None);
    m.add(
        &t(&[1.0; 8], &[8]),
        &t(&[1.0; 8], &[8]),
        Some(&t(&[1.0; 8], &[8])),
    );
    assert!((m.all.d1().unwrap() - 0.1).abs() < 1e-12);
    assert!((m.all.epe().unwrap() - 1.0).abs() < 1e-12);
    assert_eq!(m.noc.pixels, 8);
    assert_eq!(m.noc.d1(), Some(0.0));
}

#[test]
fn confusion_matrix_by_hand() {
    // Three classes. truth: 0 0 1 1 2 255; pred: 0 1 1 1 0 2.
    // Counted: (0,0) (0,1) (1,1) (1,1) (2,0); the 255 pixel is left out.
    // IoU0 = 1 / (2 + 2 − 1) = 1/3; IoU1 = 2 / (2 + 3 − 2) = 2/3;
    // IoU2 = 0 / (1 + 0 − 0) = 0. mean = 1/3. Accuracy 3/5.
    let mut cm = ConfusionMatrix::new(3);
    let truth = t(&[0.0, 0.0, 1.0, 1.0, 2.0, IGNORE_LABEL as f64], &[1, 2, 3]);
    let pred = t(&[0.0, 1.0, 1.0, 1.0, 0.0, 2.0], &[1, 2, 3]);
    cm.add(&pred, &truth);
    assert_eq!(cm.count(1, 1), 2);
    assert_eq!(cm.count(2, 0), 1);
    assert!((cm.iou(0).unwrap() - 1.0 / 3.0).abs() < 1e-12);
    assert!((cm.iou(1).unwrap() - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!(cm.iou(2), Some(0.0));
    assert!((cm.mean_iou().unwrap() - 1.0 / 3.0).abs() < 1e-12);
    assert!((cm.pixel_accuracy().unwrap() - 0.6).abs() < 1e-12);
}

#[test]
fn absent_classes_leave_the_mean() {
    // 19 classes, only class 4 present and always right: mean IoU 1.
    let mut cm = ConfusionMatrix::default();
    cm.add(&t(&[4.0, 4.0], &[2]), &t(&[4.0, 4.0], &[2]));
    assert_eq!(cm.iou(0), None);
    assert_eq!(cm.mean_iou(), Some(1.0));
    assert_eq!(ConfusionMatrix::default().mean_iou(), None);
}

#[test]
fn logits_take_the_argmax_and_matrices_merge() {
    // Two pixels, 3 classes; logits N×C×H×W = 1×3×1×2.
    // pixel 0: (0.1, 2.0, −1) → 1; pixel 1: (3, 0, 0) → 0.
    let logits = t(&[0.1, 3.0, 2.0, 0.0, -1.0, 0.0], &[1, 3, 1, 2]);
    let labels = t(&[1.0, 2.0], &[1, 1, 2]);
    let mut a = ConfusionMatrix::new(3);
    a.add_logits(&logits, &labels);
    assert_eq!(a.count(1, 1), 1);
    assert_eq!(a.count(2, 0), 1);
    let mut b = ConfusionMatrix::new(3);
    b.merge(&a);
    b.merge(&a);
    assert_eq!(b.count(2, 0), 2);
}

//! Evaluation metrics of SPEC §5: D1 (KITTI 2015) over all and over
//! non-occluded pixels, end-point error, bad-1.0, bad-2.0 and bad-4.0
//! (Middlebury's; a non-finite prediction counts wrong), and mean IoU
//! over the 19 Cityscapes train classes. Each is an accumulator: add one
//! image at a time, read the figure over the whole data set (pixel counts
//! summed over images, as KITTI's and Cityscapes' tools do).

use tensor::Tensor;

/// Number of Cityscapes train classes.
pub const NUM_CLASSES: usize = 19;
/// Label of unlabelled pixels, left out of every count.
pub const IGNORE_LABEL: usize = 255;

/// Error counts of predicted disparities against ground truth where
/// ground truth exists (`gt > 0`; 0 marks "no ground truth", as in KITTI).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DisparityErrors {
    /// Pixels with ground truth.
    pub pixels: u64,
    /// KITTI D1 outliers: |d − gt| > 3 and |d − gt| > 0.05·gt.
    pub d1_outliers: u64,
    /// Pixels with |d − gt| > 1 (Middlebury's bad-1.0).
    pub bad1: u64,
    /// Pixels with |d − gt| > 2.
    pub bad2: u64,
    /// Pixels with |d − gt| > 4 (Middlebury's bad-4.0).
    pub bad4: u64,
    /// Σ |d − gt| over pixels with ground truth and a finite prediction.
    pub abs_error_sum: f64,
    /// Pixels with ground truth whose prediction is NaN or ±∞: wrong for
    /// D1 and bad-2.0, left out of the EPE (which says how many).
    pub non_finite: u64,
}

impl DisparityErrors {
    /// Counts of one prediction against one ground-truth map. Any shapes
    /// with the same number of elements (e.g. `N×1×H×W` against `N×H×W`).
    pub fn measure(pred: &Tensor, gt: &Tensor) -> DisparityErrors {
        assert_eq!(
            pred.numel(),
            gt.numel(),
            "DisparityErrors::measure: prediction of shape {:?} against ground truth of shape {:?}",
            pred.shape(),
            gt.shape()
        );
        let mut e = DisparityErrors::default();
        for (d, g) in pred.to_vec_f64().into_iter().zip(gt.to_vec_f64()) {
            e.add(d, g);
        }
        e
    }

    /// Count one pixel: prediction `d` against ground truth `g` (`g <= 0`:
    /// no ground truth, not counted).
    pub fn add(&mut self, d: f64, g: f64) {
        if g <= 0.0 {
            return;
        }
        self.pixels += 1;
        if !d.is_finite() {
            // `err > 3` is false for NaN: without this a diverged network
            // would score 0 % outliers.
            self.non_finite += 1;
            self.d1_outliers += 1;
            self.bad1 += 1;
            self.bad2 += 1;
            self.bad4 += 1;
            return;
        }
        let err = (d - g).abs();
        self.abs_error_sum += err;
        if err > 3.0 && err > 0.05 * g {
            self.d1_outliers += 1;
        }
        self.bad1 += (err > 1.0) as u64;
        self.bad2 += (err > 2.0) as u64;
        self.bad4 += (err > 4.0) as u64;
    }

    /// Add another image's counts.
    pub fn merge(&mut self, other: &DisparityErrors) {
        self.pixels += other.pixels;
        self.d1_outliers += other.d1_outliers;
        self.bad1 += other.bad1;
        self.bad2 += other.bad2;
        self.bad4 += other.bad4;
        self.abs_error_sum += other.abs_error_sum;
        self.non_finite += other.non_finite;
    }

    fn share(&self, count: f64) -> Option<f64> {
        (self.pixels > 0).then(|| count / self.pixels as f64)
    }

    /// Share of D1 outliers (0..1); None without any ground truth.
    pub fn d1(&self) -> Option<f64> {
        self.share(self.d1_outliers as f64)
    }

    /// Mean end-point error in pixels over the pixels with ground truth
    /// and a finite prediction ([`non_finite`](Self::non_finite) counts
    /// the others); None where there are none.
    pub fn epe(&self) -> Option<f64> {
        let finite = self.pixels - self.non_finite;
        (finite > 0).then(|| self.abs_error_sum / finite as f64)
    }

    /// Share of pixels off by more than 2 (0..1); None without ground truth.
    pub fn bad2(&self) -> Option<f64> {
        self.share(self.bad2 as f64)
    }

    /// Share of pixels off by more than 1 (0..1); None without ground truth.
    pub fn bad1(&self) -> Option<f64> {
        self.share(self.bad1 as f64)
    }

    /// Share of pixels off by more than 4 (0..1); None without ground truth.
    pub fn bad4(&self) -> Option<f64> {
        self.share(self.bad4 as f64)
    }
}

/// Disparity metrics over a data set: against `disp_occ_0` (ALL) and
/// `disp_noc_0` (NOC).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StereoMetrics {
    pub all: DisparityErrors,
    pub noc: DisparityErrors,
}

impl StereoMetrics {
    /// Add one image: its prediction, the ground truth over all pixels and,
    /// where the data set has it, over non-occluded pixels.
    pub fn add(&mut self, pred: &Tensor, gt_all: &Tensor, gt_noc: Option<&Tensor>) {
        self.all.merge(&DisparityErrors::measure(pred, gt_all));
        if let Some(noc) = gt_noc {
            self.noc.merge(&DisparityErrors::measure(pred, noc));
        }
    }
}

/// Confusion matrix of segmentation over a data set: `count(t, p)` pixels
/// of true class t predicted as p. Pixels labelled [`IGNORE_LABEL`] are
/// left out.
#[derive(Clone, Debug, PartialEq)]
pub struct ConfusionMatrix {
    classes: usize,
    counts: Vec<u64>,
}

impl Default for ConfusionMatrix {
    fn default() -> Self {
        ConfusionMatrix::new(NUM_CLASSES)
    }
}

impl ConfusionMatrix {
    pub fn new(classes: usize) -> ConfusionMatrix {
        ConfusionMatrix {
            classes,
            counts: vec![0; classes * classes],
        }
    }

    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Pixels of true class `truth` predicted as `pred`.
    pub fn count(&self, truth: usize, pred: usize) -> u64 {
        self.counts[truth * self.classes + pred]
    }

    /// Add predicted class ids against labels (same number of elements;
    /// class ids stored as values). A label other than 0..classes or
    /// [`IGNORE_LABEL`] is a programming error and panics.
    pub fn add(&mut self, pred: &Tensor, labels: &Tensor) {
        assert_eq!(
            pred.numel(),
            labels.numel(),
            "ConfusionMatrix::add: prediction of shape {:?} against labels of shape {:?}",
            pred.shape(),
            labels.shape()
        );
        let c = self.classes;
        for (p, t) in pred.to_vec_f64().into_iter().zip(labels.to_vec_f64()) {
            let t = t as usize;
            if t == IGNORE_LABEL {
                continue;
            }
            let p = p as usize;
            assert!(
                t < c && p < c,
                "ConfusionMatrix::add: class {p} predicted for label {t}, outside 0..{c}"
            );
            self.counts[t * c + p] += 1;
        }
    }

    /// Add the arg-max class of `N×C×H×W` logits against `N×H×W` labels.
    pub fn add_logits(&mut self, logits: &Tensor, labels: &Tensor) {
        assert_eq!(
            logits.dim(1),
            self.classes,
            "ConfusionMatrix::add_logits: {} channels for {} classes",
            logits.dim(1),
            self.classes
        );
        self.add(&logits.argmax(1, false), labels);
    }

    pub fn merge(&mut self, other: &ConfusionMatrix) {
        assert_eq!(
            self.classes, other.classes,
            "ConfusionMatrix::merge: class counts differ"
        );
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    /// Intersection over union of one class; None where the class is
    /// neither present nor predicted.
    pub fn iou(&self, class: usize) -> Option<f64> {
        let tp = self.count(class, class);
        let truth: u64 = (0..self.classes).map(|p| self.count(class, p)).sum();
        let predicted: u64 = (0..self.classes).map(|t| self.count(t, class)).sum();
        let union = truth + predicted - tp;
        (union > 0).then(|| tp as f64 / union as f64)
    }

    /// Mean IoU over the classes that occur (in the labels or the
    /// predictions), as Cityscapes' script leaves out classes whose IoU is
    /// undefined; None when nothing was counted.
    pub fn mean_iou(&self) -> Option<f64> {
        let ious: Vec<f64> = (0..self.classes).filter_map(|c| self.iou(c)).collect();
        (!ious.is_empty()).then(|| ious.iter().sum::<f64>() / ious.len() as f64)
    }

    /// Share of counted pixels whose class is right.
    pub fn pixel_accuracy(&self) -> Option<f64> {
        let total: u64 = self.counts.iter().sum();
        let right: u64 = (0..self.classes).map(|c| self.count(c, c)).sum();
        (total > 0).then(|| right as f64 / total as f64)
    }
}

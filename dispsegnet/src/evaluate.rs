//! Running a trained network over a data set: predictions for one pair, and
//! the metrics of SPEC §5 over many (raw and post-processed, with D1 within
//! each semantic class where labels exist). Used by `train` (validation) and
//! `eval`.

use autograd::{no_grad, Var};
use layers::Module;
use serde::Serialize;
use tensor::{DType, Device, Tensor};

use crate::data::labels::CLASS_NAMES;
use crate::data::{Dataset, StereoSample};
use crate::metrics::{ConfusionMatrix, DisparityErrors, StereoMetrics, NUM_CLASSES};
use crate::model::DispSegNet;
use crate::postprocess::postprocess;
use crate::Error;

/// What the network predicts for one pair, at the pair's resolution.
pub struct Prediction {
    pub height: usize,
    pub width: usize,
    /// Refined left disparity, `1×1×H×W`, pixels.
    pub disp: Tensor,
    /// Refined right disparity.
    pub disp_right: Tensor,
    /// Left class logits, `1×C×H×W`.
    pub logits: Tensor,
    /// Every output of both views by name (`disp_init.left`, …), for `--raw`.
    pub raw: Vec<(String, Tensor)>,
}

impl Prediction {
    /// The class of each left pixel (train ids), H·W.
    pub fn classes(&self) -> Vec<u8> {
        self.logits
            .argmax(1, false)
            .to_vec_f64()
            .into_iter()
            .map(|c| c as u8)
            .collect()
    }

    /// The left disparity after the left-right check and fill of SPEC §5.
    pub fn postprocessed(&self) -> Tensor {
        postprocess(&self.disp, &self.disp_right)
    }
}

/// Images of a sample as `1×3×H×W` tensors in the model's element type.
pub fn sample_images(s: &StereoSample, dtype: DType) -> (Tensor, Tensor) {
    let shape = [1, 3, s.height, s.width];
    (
        Tensor::from_vec(s.left.clone(), &shape).to_dtype(dtype),
        Tensor::from_vec(s.right.clone(), &shape).to_dtype(dtype),
    )
}

/// Run the network on one pair in evaluation mode (batch statistics are
/// neither used nor updated) without recording a graph; the model's
/// training flag is restored afterwards by the caller's `train()`.
///
/// The images may be anywhere: they go to the model's device, and the
/// prediction comes back to the host.
pub fn predict(model: &DispSegNet, left: &Tensor, right: &Tensor) -> Prediction {
    model.eval();
    let dev = model_device(model);
    let (l, r) = (left.to_device(dev), right.to_device(dev));
    let out = no_grad(|| model.forward(&Var::constant(l), &Var::constant(r)));
    let host = |v: &Var| v.value().to_device(Device::Cpu);
    let (h, w) = (left.dim(2), left.dim(3));
    let mut raw = Vec::new();
    for (view, v) in [("left", &out.left), ("right", &out.right)] {
        raw.push((format!("disp_init.{view}"), host(&v.disp_init)));
        raw.push((format!("disp.{view}"), host(&v.disp)));
        raw.push((format!("logits.{view}"), host(&v.logits)));
        raw.push((format!("embedding.{view}"), host(&v.embedding)));
        raw.push((format!("embedding_lo.{view}"), host(&v.embedding_lo)));
    }
    Prediction {
        height: h,
        width: w,
        disp: host(&out.left.disp),
        disp_right: host(&out.right.disp),
        logits: host(&out.left.logits),
        raw,
    }
}

/// Disparity figures over a data set (None where there is no ground truth).
#[derive(Clone, Debug, Default, Serialize)]
pub struct DisparityFigures {
    pub d1_all: Option<f64>,
    pub d1_noc: Option<f64>,
    pub epe: Option<f64>,
    pub bad1: Option<f64>,
    pub bad2: Option<f64>,
    pub bad4: Option<f64>,
    pub pixels: u64,
    /// Pixels with ground truth whose prediction was NaN or ±∞: counted
    /// wrong in D1 and bad-2.0, left out of the EPE.
    pub non_finite: u64,
}

impl DisparityFigures {
    /// The figures of accumulated metrics (D1-noc where NOC ground truth was given).
    pub fn from_metrics(m: &StereoMetrics) -> DisparityFigures {
        DisparityFigures {
            d1_all: m.all.d1(),
            d1_noc: m.noc.d1(),
            epe: m.all.epe(),
            bad1: m.all.bad1(),
            bad2: m.all.bad2(),
            bad4: m.all.bad4(),
            pixels: m.all.pixels,
            non_finite: m.all.non_finite,
        }
    }
}

/// D1 of the pixels of one semantic class (the paper's per-class analysis).
#[derive(Clone, Debug, Serialize)]
pub struct ClassD1 {
    pub class: String,
    pub pixels: u64,
    pub d1: Option<f64>,
}

/// The first train id of the Cityscapes "things" (person, rider, car,
/// truck, bus, train, motorcycle, bicycle: ids 11 to 18): the foreground
/// of D1-fg, an approximation of KITTI's (whose foreground is the cars'
/// masks). Background is every other pixel with ground truth, unlabelled
/// ones included, so the two split D1-all.
pub const FIRST_THING: usize = 11;

/// Everything `evaluate` measures.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EvalReport {
    /// Where the pairs came from (folder, split, how many).
    pub data: String,
    pub pairs: usize,
    pub has_disparity: bool,
    pub has_labels: bool,
    pub raw: DisparityFigures,
    pub postprocessed: Option<DisparityFigures>,
    pub miou: Option<f64>,
    pub per_class: Vec<ClassD1>,
    /// D1-all on foreground pixels (the Cityscapes things) and on the
    /// others (KITTI's D1-fg and D1-bg), raw; where labels are present.
    pub d1_fg: Option<f64>,
    pub d1_bg: Option<f64>,
}

/// The element type the model's parameters are stored in.
pub fn model_dtype(model: &DispSegNet) -> DType {
    let mut dtype = DType::F32;
    model.visit_params("", &mut |_, p| dtype = p.value().dtype());
    dtype
}

/// The device the model's parameters live on.
pub fn model_device(model: &DispSegNet) -> Device {
    let mut device = Device::Cpu;
    model.visit_params("", &mut |_, p| device = p.value().device());
    device
}

fn gt_tensor(v: &[f32], h: usize, w: usize) -> Tensor {
    Tensor::from_vec(v.to_vec(), &[1, 1, h, w])
}

/// Evaluate `model` on the pairs `indices` of `ds`; `on_pair` sees each
/// sample with its prediction (to write images, say). With `post` the
/// post-processed disparity is measured as well.
pub fn evaluate(
    model: &DispSegNet,
    ds: &dyn Dataset,
    indices: impl IntoIterator<Item = usize>,
    post: bool,
    mut on_pair: impl FnMut(&StereoSample, &Prediction) -> Result<(), Error>,
) -> Result<EvalReport, Error> {
    let dtype = model_dtype(model);
    let mut raw = StereoMetrics::default();
    let mut processed = StereoMetrics::default();
    let mut confusion = ConfusionMatrix::new(NUM_CLASSES);
    let mut per_class = vec![DisparityErrors::default(); NUM_CLASSES];
    let (mut foreground, mut background) = (DisparityErrors::default(), DisparityErrors::default());
    let mut report = EvalReport {
        data: ds.source(),
        ..EvalReport::default()
    };
    for i in indices {
        let s = ds.get(i)?;
        let (left, right) = sample_images(&s, dtype);
        let pred = predict(model, &left, &right);
        let (h, w) = (s.height, s.width);
        if let Some(all) = &s.disp_occ {
            let gt_all = gt_tensor(all, h, w);
            let gt_noc = s.disp_noc.as_ref().map(|v| gt_tensor(v, h, w));
            raw.add(&pred.disp, &gt_all, gt_noc.as_ref());
            if post {
                processed.add(&pred.postprocessed(), &gt_all, gt_noc.as_ref());
            }
            if let Some(labels) = &s.labels {
                // One pass: each labelled pixel goes to its class, and to
                // the foreground or the background.
                let d = pred.disp.to_vec_f64();
                for ((&d, &g), &l) in d.iter().zip(all).zip(labels) {
                    let l = l as usize;
                    let thing = (FIRST_THING..NUM_CLASSES).contains(&l);
                    let side = if thing {
                        &mut foreground
                    } else {
                        &mut background
                    };
                    side.add(d, g as f64);
                    if let Some(class) = per_class.get_mut(l) {
                        class.add(d, g as f64);
                    }
                }
            }
        }
        if let Some(labels) = &s.labels {
            let l: Vec<f32> = labels.iter().map(|&v| v as f32).collect();
            confusion.add_logits(&pred.logits, &Tensor::from_vec(l, &[1, h, w]));
        }
        report.has_disparity |= s.disp_occ.is_some();
        report.has_labels |= s.labels.is_some();
        report.pairs += 1;
        on_pair(&s, &pred)?;
    }
    report.raw = DisparityFigures::from_metrics(&raw);
    report.postprocessed = post.then(|| DisparityFigures::from_metrics(&processed));
    report.miou = confusion.mean_iou();
    report.d1_fg = foreground.d1();
    report.d1_bg = background.d1();
    report.per_class = per_class
        .iter()
        .zip(CLASS_NAMES)
        .filter(|(e, _)| e.pixels > 0)
        .map(|(e, name)| ClassD1 {
            class: name.to_string(),
            pixels: e.pixels,
            d1: e.d1(),
        })
        .collect();
    Ok(report)
}

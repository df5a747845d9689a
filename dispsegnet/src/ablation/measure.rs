//! What the ablation measures of one trained network: D1 counts pair by
//! pair (so a run's D1 has a standard error, and two runs on the same
//! pairs a paired one), the counts within each class, EPE and mIoU.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::stats::Counts;
use crate::data::labels::CLASS_NAMES;
use crate::data::Dataset;
use crate::evaluate::{model_dtype, predict, sample_images};
use crate::metrics::{ConfusionMatrix, DisparityErrors, NUM_CLASSES};
use crate::model::DispSegNet;
use crate::Error;

/// D1 counts of one validation pair: (outliers, pixels with ground truth)
/// over all pixels and over the non-occluded ones.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairCounts {
    pub name: String,
    pub all: Counts,
    pub noc: Counts,
}

/// One network measured on a validation set, raw (no post-processing).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Which pairs (the data set's own description).
    pub source: String,
    pub pairs: Vec<PairCounts>,
    pub epe: Option<f64>,
    pub miou: Option<f64>,
    /// D1 counts (outliers, pixels) within each class present.
    pub per_class: BTreeMap<String, Counts>,
    /// The mean of L_s's semantic weight exp(−mean_c|∂² e|) over both
    /// axes, all positions and pairs, on the left embedding at its own
    /// resolution (SPEC §4): near 1 where the embedding is smooth, lower
    /// where it has edges.
    #[serde(default)]
    pub semantic_weight: Option<f64>,
}

/// The sum and count of exp(−mean_c|∂² e|) along x and y of an `N×C×h×w`
/// map given as its values.
fn semantic_weight_sum(e: &[f64], shape: &[usize]) -> (f64, usize) {
    let [n, c, h, w] = shape else {
        panic!("an embedding is N×C×h×w, not {shape:?}");
    };
    let (n, c, h, w) = (*n, *c, *h, *w);
    let at = |b: usize, ch: usize, y: usize, x: usize| e[((b * c + ch) * h + y) * w + x];
    let (mut sum, mut count) = (0.0, 0);
    for b in 0..n {
        for y in 0..h {
            for x in 0..w {
                let mut along = |inner: bool, d2: &dyn Fn(usize) -> f64| {
                    if inner {
                        let m = (0..c).map(|ch| d2(ch).abs()).sum::<f64>() / c as f64;
                        sum += (-m).exp();
                        count += 1;
                    }
                };
                along(x > 0 && x + 1 < w, &|ch| {
                    at(b, ch, y, x + 1) - 2.0 * at(b, ch, y, x) + at(b, ch, y, x - 1)
                });
                along(y > 0 && y + 1 < h, &|ch| {
                    at(b, ch, y + 1, x) - 2.0 * at(b, ch, y, x) + at(b, ch, y - 1, x)
                });
            }
        }
    }
    (sum, count)
}

fn counts(e: &DisparityErrors) -> Counts {
    (e.d1_outliers, e.pixels)
}

/// Sum of a list of counts.
pub fn total(counts: impl IntoIterator<Item = Counts>) -> Counts {
    counts
        .into_iter()
        .fold((0, 0), |(o, n), (a, b)| (o + a, n + b))
}

/// D1 of counts: outliers over pixels; None without pixels.
pub fn d1((outliers, pixels): Counts) -> Option<f64> {
    (pixels > 0).then(|| outliers as f64 / pixels as f64)
}

/// Pairs are made (read or generated) this many at a time, in parallel,
/// and then run through the network one by one.
const BATCH: usize = 16;

/// Run `model` over every pair of `ds` (in evaluation mode) and count;
/// `source` says which pairs these are.
pub fn measure(model: &DispSegNet, ds: &dyn Dataset, source: String) -> Result<Measurement, Error> {
    let dtype = model_dtype(model);
    let mut pairs = Vec::with_capacity(ds.len());
    let mut all_total = DisparityErrors::default();
    let mut classes = vec![DisparityErrors::default(); NUM_CLASSES];
    let mut confusion = ConfusionMatrix::new(NUM_CLASSES);
    let (mut weight_sum, mut weight_count) = (0.0, 0);
    for start in (0..ds.len()).step_by(BATCH) {
        let end = (start + BATCH).min(ds.len());
        let samples = (start..end)
            .into_par_iter()
            .map(|i| ds.get(i))
            .collect::<Result<Vec<_>, _>>()?;
        for s in samples {
            let (left, right) = sample_images(&s, dtype);
            let pred = predict(model, &left, &right);
            let disp = pred.disp.to_vec_f64();
            let (mut all, mut noc) = (DisparityErrors::default(), DisparityErrors::default());
            if let Some(gt) = &s.disp_occ {
                for (k, (&d, &g)) in disp.iter().zip(gt).enumerate() {
                    all.add(d, g as f64);
                    if let Some(class) = s
                        .labels
                        .as_ref()
                        .and_then(|l| classes.get_mut(l[k] as usize))
                    {
                        class.add(d, g as f64);
                    }
                }
            }
            if let Some(gt) = &s.disp_noc {
                for (&d, &g) in disp.iter().zip(gt) {
                    noc.add(d, g as f64);
                }
            }
            if let Some(labels) = &s.labels {
                let l: Vec<f32> = labels.iter().map(|&v| v as f32).collect();
                confusion.add_logits(
                    &pred.logits,
                    &tensor::Tensor::from_vec(l, &[1, s.height, s.width]),
                );
            }
            if let Some((_, e)) = pred.raw.iter().find(|(n, _)| n == "embedding_lo.left") {
                let (sum, count) = semantic_weight_sum(&e.to_vec_f64(), e.shape());
                weight_sum += sum;
                weight_count += count;
            }
            all_total.merge(&all);
            pairs.push(PairCounts {
                name: s.name.clone(),
                all: counts(&all),
                noc: counts(&noc),
            });
        }
    }
    Ok(Measurement {
        source,
        pairs,
        epe: all_total.epe(),
        miou: confusion.mean_iou(),
        per_class: classes
            .iter()
            .zip(CLASS_NAMES)
            .filter(|(e, _)| e.pixels > 0)
            .map(|(e, name)| (name.to_string(), counts(e)))
            .collect(),
        semantic_weight: (weight_count > 0).then(|| weight_sum / weight_count as f64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mean_semantic_weight_is_lowered_by_edges_only() {
        // One channel, 1×4: flat gives 1 at both interior columns (no rows
        // to take y differences over); a step 0, 0, 1, 1 gives
        // |∂²x| = 1 at both: exp(−1).
        assert_eq!(semantic_weight_sum(&[2.0; 4], &[1, 1, 1, 4]), (2.0, 2));
        let (s, n) = semantic_weight_sum(&[0.0, 0.0, 1.0, 1.0], &[1, 1, 1, 4]);
        assert_eq!(n, 2);
        assert!((s / 2.0 - (-1.0f64).exp()).abs() < 1e-15);
        // Two channels average: the step in one of them halves the exponent.
        let (s, _) = semantic_weight_sum(&[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0], &[1, 2, 1, 4]);
        assert!((s / 2.0 - (-0.5f64).exp()).abs() < 1e-15);
    }
}

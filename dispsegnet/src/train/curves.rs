//! The curves of `curves.png`, gathered from the log's records in bounded
//! memory: a step curve keeps at most [`MAX_POINTS`] points, each the mean
//! of a run of consecutive steps, so a run of a million steps costs what a
//! run of a few thousand does. (Each record is written to `log.jsonl` and
//! then dropped; before, every one stayed in memory, 1.7 KiB a step.)

use std::collections::BTreeMap;

use super::log::Record;
use crate::loss::term_kind;
use crate::plot::{Panel, Series};

/// The most points one step curve keeps; past that, neighbours merge.
pub const MAX_POINTS: usize = 2048;

/// A curve over steps. Point k is the mean of the steps in
/// `[k·width, (k+1)·width)`; when there are more than [`MAX_POINTS`],
/// `width` doubles and each pair of neighbours becomes one point. Until then
/// (width 1) every step is its own point.
#[derive(Clone, Debug)]
struct StepCurve {
    width: u64,
    bins: Vec<Bin>,
}

/// Sums over the steps of one bin.
#[derive(Clone, Copy, Debug)]
struct Bin {
    key: u64,
    step_sum: f64,
    value_sum: f64,
    count: u64,
}

impl Default for StepCurve {
    fn default() -> StepCurve {
        StepCurve {
            width: 1,
            bins: Vec::new(),
        }
    }
}

impl StepCurve {
    /// Add the value of `step`; steps come in increasing order.
    fn add(&mut self, step: u64, value: f64) {
        let key = step / self.width;
        match self.bins.last_mut() {
            Some(bin) if bin.key == key => {
                bin.step_sum += step as f64;
                bin.value_sum += value;
                bin.count += 1;
            }
            _ => self.bins.push(Bin {
                key,
                step_sum: step as f64,
                value_sum: value,
                count: 1,
            }),
        }
        if self.bins.len() > MAX_POINTS {
            self.coarsen();
        }
    }

    /// Double the width: bins 2j and 2j+1 become bin j.
    fn coarsen(&mut self) {
        self.width *= 2;
        let mut merged: Vec<Bin> = Vec::with_capacity(self.bins.len() / 2 + 1);
        for bin in &self.bins {
            let key = bin.key / 2;
            match merged.last_mut() {
                Some(m) if m.key == key => {
                    m.step_sum += bin.step_sum;
                    m.value_sum += bin.value_sum;
                    m.count += bin.count;
                }
                _ => merged.push(Bin { key, ..*bin }),
            }
        }
        self.bins = merged;
    }

    /// (mean step, mean value) of each bin.
    fn points(&self) -> Vec<(f64, f64)> {
        self.bins
            .iter()
            .map(|b| (b.step_sum / b.count as f64, b.value_sum / b.count as f64))
            .collect()
    }
}

/// The training loss, its terms by kind, and the validation metrics.
#[derive(Clone, Debug, Default)]
pub struct Curves {
    total: StepCurve,
    /// Each kind of loss (photometric, consistency, …) summed over stages
    /// and views.
    kinds: BTreeMap<String, StepCurve>,
    /// D1-all, D1-noc, EPE and mIoU at each validation (few: kept whole).
    validation: [Vec<(f64, f64)>; 4],
}

impl Curves {
    pub fn add(&mut self, record: &Record) {
        match record {
            Record::Step(s) if !s.skipped => {
                self.total.add(s.step, s.loss);
                let mut by_kind: BTreeMap<&str, f64> = BTreeMap::new();
                for (name, v) in &s.terms {
                    *by_kind.entry(term_kind(name)).or_default() += v;
                }
                for (kind, v) in by_kind {
                    if !self.kinds.contains_key(kind) {
                        self.kinds.insert(kind.to_string(), StepCurve::default());
                    }
                    self.kinds
                        .get_mut(kind)
                        .expect("just inserted")
                        .add(s.step, v);
                }
            }
            Record::Validation(v) => {
                let x = v.validation_step as f64;
                let values = [v.d1_all, v.d1_noc, v.epe, v.miou];
                for (points, value) in self.validation.iter_mut().zip(values) {
                    if let Some(value) = value {
                        points.push((x, value));
                    }
                }
            }
            Record::Step(_) | Record::Resources(_) => {}
        }
    }

    /// The panels of `curves.png`: the loss with each of its terms found
    /// in the log (built-in or not), then each validation metric in its
    /// own unit: D1 (all and non-occluded pixels) in %, EPE in pixels,
    /// mIoU in %.
    pub fn panels(&self) -> [Panel; 4] {
        let series = |name: &str, points: Vec<(f64, f64)>| Series {
            name: name.to_string(),
            points,
        };
        let mut loss = vec![series("total", self.total.points())];
        loss.extend(self.kinds.iter().map(|(k, c)| series(k, c.points())));
        let [d1_all, d1_noc, epe, miou] = &self.validation;
        let percent = |p: &[(f64, f64)]| p.iter().map(|&(x, y)| (x, 100.0 * y)).collect();
        let panel = |title: &str, y_label: &str, series: Vec<Series>, log_y| Panel {
            title: title.into(),
            y_label: y_label.into(),
            series,
            log_y,
            ..Panel::default()
        };
        [
            panel(
                "training loss and its terms (each summed over stages and views)",
                "loss (log scale)",
                loss,
                true,
            ),
            panel(
                "validation: D1, pixels with error > 3 px and > 5 %",
                "D1 (%)",
                vec![
                    series("D1-all", percent(d1_all)),
                    series("D1-noc", percent(d1_noc)),
                ],
                false,
            ),
            panel(
                "validation: end-point error",
                "EPE (px)",
                vec![series("EPE", epe.clone())],
                false,
            ),
            panel(
                "validation: mean IoU of the segmentation",
                "mIoU (%)",
                vec![series("mIoU", percent(miou))],
                false,
            ),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::log::StepRecord;

    fn step(step: u64, loss: f64, terms: &[(&str, f64)]) -> Record {
        Record::Step(StepRecord {
            step,
            loss,
            terms: terms.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            lr: 1e-3,
            seconds: 0.1,
            skipped: false,
        })
    }

    #[test]
    fn a_short_run_keeps_every_step() {
        let mut c = Curves::default();
        for s in 1..=100 {
            c.add(&step(s, s as f64, &[]));
        }
        let want: Vec<(f64, f64)> = (1..=100).map(|s| (s as f64, s as f64)).collect();
        assert_eq!(c.total.points(), want);
    }

    #[test]
    fn a_long_run_keeps_bounded_means_of_neighbouring_steps() {
        let mut c = Curves::default();
        let n = 1_000_000u64;
        for s in 1..=n {
            c.add(&step(s, (s % 7) as f64, &[]));
        }
        let points = c.total.points();
        assert!(
            points.len() <= MAX_POINTS && points.len() > MAX_POINTS / 2,
            "{} points",
            points.len()
        );
        // Bins of a power-of-two width, in step order, covering every step.
        assert!(c.total.width.is_power_of_two());
        assert!(points.windows(2).all(|w| w[0].0 < w[1].0));
        let count: u64 = c.total.bins.iter().map(|b| b.count).sum();
        assert_eq!(count, n);
        let total: f64 = c.total.bins.iter().map(|b| b.value_sum).sum();
        let want: f64 = (1..=n).map(|s| (s % 7) as f64).sum();
        assert_eq!(total, want);
        // A full bin's mean of s % 7 over many steps is close to 3.
        let (_, mid) = points[points.len() / 2];
        assert!((mid - 3.0).abs() < 0.05, "{mid}");
    }

    #[test]
    fn terms_are_summed_by_kind_and_skipped_steps_left_out() {
        let mut c = Curves::default();
        let terms = [
            ("stage0.photometric.left", 1.0),
            ("stage0.photometric.right", 2.0),
            ("stage1.photometric.left", 4.0),
            ("stage0.smooth.left", 0.5),
        ];
        c.add(&step(1, 7.5, &terms));
        let mut skipped = step(2, f64::NAN, &terms);
        if let Record::Step(s) = &mut skipped {
            s.skipped = true;
        }
        c.add(&skipped);
        let [loss, ..] = c.panels();
        let got: Vec<(&str, Vec<(f64, f64)>)> = loss
            .series
            .iter()
            .map(|s| (s.name.as_str(), s.points.clone()))
            .collect();
        assert_eq!(
            got,
            [
                ("total", vec![(1.0, 7.5)]),
                ("photometric", vec![(1.0, 7.0)]),
                ("smooth", vec![(1.0, 0.5)]),
            ]
        );
    }

    #[test]
    fn terms_of_any_name_are_plotted() {
        // A term of one's own need not follow the built-in names.
        let mut c = Curves::default();
        c.add(&step(1, 3.0, &[("edge-aware", 1.0), ("mine.left", 2.0)]));
        let [loss, ..] = c.panels();
        let names: Vec<&str> = loss.series.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["total", "edge-aware", "mine"]);
    }

    #[test]
    fn each_validation_metric_has_its_panel_and_unit() {
        let mut c = Curves::default();
        c.add(&Record::Validation(crate::train::log::ValidationRecord {
            validation_step: 100,
            pairs: 8,
            d1_all: Some(0.25),
            d1_noc: Some(0.125),
            epe: Some(2.5),
            miou: Some(0.4),
        }));
        let [_, d1, epe, miou] = c.panels();
        let of = |p: &Panel| {
            let v: Vec<(String, Vec<(f64, f64)>)> = p
                .series
                .iter()
                .map(|s| (s.name.clone(), s.points.clone()))
                .collect();
            (p.y_label.clone(), v)
        };
        assert_eq!(
            of(&d1),
            (
                "D1 (%)".into(),
                vec![
                    ("D1-all".into(), vec![(100.0, 25.0)]),
                    ("D1-noc".into(), vec![(100.0, 12.5)])
                ]
            )
        );
        assert_eq!(
            of(&epe),
            ("EPE (px)".into(), vec![("EPE".into(), vec![(100.0, 2.5)])])
        );
        assert_eq!(
            of(&miou),
            (
                "mIoU (%)".into(),
                vec![("mIoU".into(), vec![(100.0, 40.0)])]
            )
        );
    }
}

//! The paper's loss-ablation experiment: its six rows (which loss terms
//! each trains on), the figures of each run, and the tables and chart
//! `ablation` writes from them.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::loss::{LossSet, TableTerm};
use crate::plot::{render_bars, write_png, Bar};

/// One row of the paper's table: the terms it trains on and the paper's
/// D1 (in %) on the KITTI 2015 training set, no pretraining, no
/// post-processing.
pub struct Row {
    pub number: usize,
    pub losses: &'static str,
    pub paper_noc: f64,
    pub paper_all: f64,
}

pub const ROWS: [Row; 6] = [
    Row {
        number: 1,
        losses: "init.p,init.c,init.r",
        paper_noc: 7.18,
        paper_all: 8.75,
    },
    Row {
        number: 2,
        losses: "init.p,init.c,init.r,ref.p,ref.c",
        paper_noc: 7.04,
        paper_all: 8.60,
    },
    Row {
        number: 3,
        losses: "init.p,init.c,init.r,seg",
        paper_noc: 6.70,
        paper_all: 8.14,
    },
    Row {
        number: 4,
        losses: "init.p,init.c,init.r,ref.p,ref.c,ref.s",
        paper_noc: 6.53,
        paper_all: 6.94,
    },
    Row {
        number: 5,
        losses: "ref.p,ref.c,ref.s,seg",
        paper_noc: 5.99,
        paper_all: 6.42,
    },
    Row {
        number: 6,
        losses: "init.p,init.c,init.r,ref.p,ref.c,ref.s,seg",
        paper_noc: 5.93,
        paper_all: 6.32,
    },
];

/// The rows of the paper's per-class table: without L_s and L_seg, with
/// L_s, with both.
pub const PER_CLASS_ROWS: [usize; 3] = [2, 4, 6];

impl Row {
    pub fn loss_set(&self) -> LossSet {
        self.losses.parse().expect("the rows name known terms")
    }

    /// The run folder of this row and seed under the ablation's folder.
    pub fn folder(&self, seed: u64) -> String {
        format!("row{}-seed{seed}", self.number)
    }
}

/// What one finished run measured on the validation split.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunFigures {
    pub row: usize,
    pub seed: u64,
    pub losses: String,
    pub d1_all: Option<f64>,
    pub d1_noc: Option<f64>,
    pub epe: Option<f64>,
    pub miou: Option<f64>,
    pub validation_pairs: usize,
    /// D1 within each semantic class present: class name → (pixels, D1).
    pub per_class: BTreeMap<String, (u64, Option<f64>)>,
}

impl RunFigures {
    /// The figures of a finished run folder (its `validation.json`, as
    /// `train` writes it at the end).
    pub fn read(dir: &Path, row: &Row, seed: u64) -> Result<RunFigures> {
        let path = dir.join("validation.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{}: not the JSON `train` writes", path.display()))?;
        let raw = &v["raw"];
        let per_class = v["per_class"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|c| {
                        Some((
                            c["class"].as_str()?.to_string(),
                            (c["pixels"].as_u64()?, c["d1"].as_f64()),
                        ))
                    })
                    .collect()
            })
            .unwrap_or_default();
        Ok(RunFigures {
            row: row.number,
            seed,
            losses: row.losses.to_string(),
            d1_all: raw["d1_all"].as_f64(),
            d1_noc: raw["d1_noc"].as_f64(),
            epe: raw["epe"].as_f64(),
            miou: v["miou"].as_f64(),
            validation_pairs: v["pairs"].as_u64().unwrap_or(0) as usize,
            per_class,
        })
    }
}

/// Mean and sample standard deviation (0 for one value); None for none.
pub fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    Some((mean, var.sqrt()))
}

fn row_values(runs: &[RunFigures], row: usize, f: impl Fn(&RunFigures) -> Option<f64>) -> Vec<f64> {
    runs.iter()
        .filter(|r| r.row == row)
        .filter_map(f)
        .map(|v| 100.0 * v)
        .collect()
}

fn cell(values: &[f64]) -> String {
    match mean_std(values) {
        Some((m, s)) => format!("{m:.2} ± {s:.2}"),
        None => "—".into(),
    }
}

/// `ablation.md`: the loss table in the paper's layout with our D1 (mean
/// ± standard deviation over the seeds) beside the paper's, then the
/// per-class table.
pub fn markdown(runs: &[RunFigures], seeds: &[u64], data: &str, steps: u64) -> String {
    let mut s = String::new();
    s.push_str("# Loss ablation (the paper's table 2)\n\n");
    s.push_str(&format!(
        "Data: {data}; {steps} steps a run; seeds {}; D1 in % on the validation split, mean ± standard deviation over the seeds, no post-processing. The paper's columns are its KITTI 2015 figures (training set, no pretraining), for comparison of the order, not the values.\n\n",
        seeds.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")
    ));
    let names: Vec<&str> = TableTerm::ALL.iter().map(|t| t.name()).collect();
    s.push_str(&format!(
        "| row | {} | D1-noc | D1-all | paper's NOC | paper's All |\n",
        names.join(" | ")
    ));
    s.push_str(&format!("|{}\n", "---|".repeat(names.len() + 5)));
    for row in &ROWS {
        let set = row.loss_set();
        let ticks: Vec<&str> = TableTerm::ALL
            .iter()
            .map(|&t| if set.contains(t) { "✓" } else { "" })
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {:.2} |\n",
            row.number,
            ticks.join(" | "),
            cell(&row_values(runs, row.number, |r| r.d1_noc)),
            cell(&row_values(runs, row.number, |r| r.d1_all)),
            row.paper_noc,
            row.paper_all
        ));
    }
    s.push_str("\n## D1 within each class (the paper's table 3)\n\n");
    s.push_str("Rows 2 (without L_s and L_seg), 4 (with L_s) and 6 (with both); D1-all in %, mean over the seeds; the changes in percentage points.\n\n");
    s.push_str("| class | pixels | row 2 | row 4 | row 6 | 2 → 4 | 4 → 6 |\n|---|---|---|---|---|---|---|\n");
    // Pixels of a class: the mean over the runs (each seed has its scenes).
    let mut counts: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    for r in runs.iter().filter(|r| PER_CLASS_ROWS.contains(&r.row)) {
        for (c, (px, _)) in &r.per_class {
            counts.entry(c).or_default().push(*px);
        }
    }
    let mut classes: Vec<(&str, u64)> = counts
        .into_iter()
        .map(|(c, v)| (c, v.iter().sum::<u64>() / v.len() as u64))
        .collect();
    classes.sort_by_key(|c| std::cmp::Reverse(c.1));
    for (class, pixels) in classes {
        let means: Vec<Option<f64>> = PER_CLASS_ROWS
            .iter()
            .map(|&row| {
                let v = row_values(runs, row, |r| r.per_class.get(class).and_then(|c| c.1));
                mean_std(&v).map(|m| m.0)
            })
            .collect();
        let pct = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.2}"));
        let delta = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => format!("{:+.2}", b - a),
            _ => "—".into(),
        };
        s.push_str(&format!(
            "| {class} | {pixels} | {} | {} | {} | {} | {} |\n",
            pct(means[0]),
            pct(means[1]),
            pct(means[2]),
            delta(means[0], means[1]),
            delta(means[1], means[2])
        ));
    }
    s
}

/// `ablation.png`: D1-all per row, the bar at the mean over the seeds and
/// the whisker from the lowest to the highest seed.
pub fn write_chart(runs: &[RunFigures], path: &Path) -> Result<(), crate::Error> {
    let bars: Vec<Bar> = ROWS
        .iter()
        .map(|row| {
            let v = row_values(runs, row.number, |r| r.d1_all);
            let (mean, _) = mean_std(&v).unwrap_or((f64::NAN, 0.0));
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            Bar {
                label: format!("row {}", row.number),
                value: mean,
                lo,
                hi,
            }
        })
        .collect();
    let img = render_bars(
        "D1-all (%) per row of the loss table: mean over the seeds, whisker from lowest to highest",
        &bars,
        960,
        360,
    );
    write_png(&img, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(row: usize, seed: u64, all: f64, pole: f64) -> RunFigures {
        RunFigures {
            row,
            seed,
            losses: ROWS[row - 1].losses.into(),
            d1_all: Some(all),
            d1_noc: Some(all / 2.0),
            epe: Some(1.0),
            miou: None,
            validation_pairs: 40,
            per_class: [("pole".to_string(), (100, Some(pole)))].into(),
        }
    }

    #[test]
    fn rows_are_the_papers() {
        let sets: Vec<LossSet> = ROWS.iter().map(Row::loss_set).collect();
        assert_eq!(sets[5], LossSet::all());
        assert!(!sets[0].has_refinement() && !sets[2].has_refinement());
        assert!(sets[4].iter().all(|t| !t.name().starts_with("init.")));
    }

    #[test]
    fn the_table_gives_mean_and_spread_and_per_class_changes() {
        let runs = [
            run(2, 0, 0.10, 0.30),
            run(2, 1, 0.20, 0.50),
            run(4, 0, 0.08, 0.45),
            run(6, 0, 0.06, 0.20),
        ];
        let md = markdown(&runs, &[0, 1], "synthetic", 100);
        // Row 2: 10 % and 20 %: mean 15, sample sd 7.07.
        assert!(md.contains("| 15.00 ± 7.07 |"), "{md}");
        assert!(md.contains("| 8.00 ± 0.00 |"), "{md}");
        assert!(md.contains("| 7.04 | 8.60 |"), "{md}");
        // Pole: 40 → 45 → 20.
        assert!(
            md.contains("| pole | 100 | 40.00 | 45.00 | 20.00 | +5.00 | -25.00 |"),
            "{md}"
        );
        assert_eq!(mean_std(&[]), None);
    }
}

//! What `ablation` writes from its runs: `ablation.md` (the paired
//! comparisons first, then the paper's table with our D1 beside its
//! figures, then the per-class comparisons) and `ablation.png` (the
//! differences with their intervals).

use std::collections::BTreeMap;
use std::path::Path;

use super::paired::{compare, d1_all, d1_all_counts, d1_noc, d1_noc_counts, Figure, Paired};
use super::stats::MeanInterval;
use super::{terms_added, Row, RunFigures, Varied, COMPARISONS, PER_CLASS_COMPARISONS, ROWS};
use crate::loss::TableTerm;
use crate::plot::{save_png, Panel, Series, XAxis};

/// What the runs of one table share, for its reader.
pub struct Setup {
    /// The training data, in words.
    pub data: String,
    pub steps: u64,
    /// The seed numbers, and what each one sets.
    pub seeds: Vec<u64>,
    pub varied: Varied,
    /// The validation pairs, in words.
    pub validation: String,
}

fn row(number: usize) -> &'static Row {
    Row::numbered(number).expect("the comparisons name rows of the table")
}

/// A difference in points with its interval, or "(n = 1)" for one seed.
fn difference_cell(m: &MeanInterval) -> String {
    match m.half_width {
        Some(h) => format!("{:+.2} [{:+.2}, {:+.2}]", m.mean, m.mean - h, m.mean + h),
        None => format!("{:+.2} (n = {})", m.mean, m.n),
    }
}

fn sign_cell(p: &Paired) -> String {
    format!("{} of {}", p.better, p.difference.n)
}

/// Mean ± standard deviation over the seeds, in %; the count where it is
/// 1 or fewer than `seeds` (a run that had no figure).
fn mean_cell(values: &[f64], seeds: usize) -> String {
    let Some(m) = MeanInterval::of(values) else {
        return "—".into();
    };
    match m.sd {
        Some(sd) if m.n == seeds => format!("{:.2} ± {sd:.2}", m.mean),
        Some(sd) => format!("{:.2} ± {sd:.2} (n = {})", m.mean, m.n),
        None => format!("{:.2} (n = 1)", m.mean),
    }
}

fn row_values(runs: &[RunFigures], row: usize, f: impl Fn(&RunFigures) -> Option<f64>) -> Vec<f64> {
    runs.iter()
        .filter(|r| r.row == row)
        .filter_map(f)
        .map(|v| 100.0 * v)
        .collect()
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    (n > 0).then(|| {
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    })
}

fn paired_table(runs: &[RunFigures]) -> String {
    let mut s = String::from(
        "| rows | terms | seeds | D1-all Δ (95 % CI) | better | D1-noc Δ (95 % CI) | better | meas. s.e. (All) | paper's Δ All | paper's Δ NOC |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (from, to) in COMPARISONS {
        let all = compare(runs, from, to, d1_all, Some(&d1_all_counts));
        let noc = compare(runs, from, to, d1_noc, Some(&d1_noc_counts));
        let cells = |p: &Option<Paired>| match p {
            Some(p) => (difference_cell(&p.difference), sign_cell(p)),
            None => ("—".into(), "—".into()),
        };
        let ((all_d, all_b), (noc_d, noc_b)) = (cells(&all), cells(&noc));
        let n = all.as_ref().map_or(0, |p| p.difference.n);
        let se = all
            .as_ref()
            .and_then(|p| p.measurement_se)
            .map_or("—".into(), |v| format!("{v:.2}"));
        let (a, b) = (row(from), row(to));
        s.push_str(&format!(
            "| {from} → {to} | {} | {n} | {all_d} | {all_b} | {noc_d} | {noc_b} | {se} | {:+.2} | {:+.2} |\n",
            terms_added(a, b),
            b.paper_all - a.paper_all,
            b.paper_noc - a.paper_noc,
        ));
    }
    s
}

fn rows_table(runs: &[RunFigures], seeds: usize) -> String {
    let names: Vec<&str> = TableTerm::ALL.iter().map(|t| t.name()).collect();
    let mut s = format!(
        "| row | {} | D1-noc | D1-all | s.e. of one run's D1-all | mean S | paper's NOC | paper's All |\n|{}\n",
        names.join(" | "),
        "---|".repeat(names.len() + 7)
    );
    for row in &ROWS {
        let set = row.loss_set();
        let ticks: Vec<&str> = TableTerm::ALL
            .iter()
            .map(|&t| if set.contains(t) { "✓" } else { "" })
            .collect();
        let se = median(row_values(runs, row.number, |r| r.d1_all_se))
            .map_or("—".into(), |v| format!("{v:.2}"));
        let weights: Vec<f64> = runs
            .iter()
            .filter(|r| r.row == row.number)
            .filter_map(|r| r.semantic_weight)
            .collect();
        let weight = MeanInterval::of(&weights).map_or("—".into(), |m| format!("{:.3}", m.mean));
        s.push_str(&format!(
            "| {} | {} | {} | {} | {se} | {weight} | {:.2} | {:.2} |\n",
            row.number,
            ticks.join(" | "),
            mean_cell(&row_values(runs, row.number, |r| r.d1_noc), seeds),
            mean_cell(&row_values(runs, row.number, |r| r.d1_all), seeds),
            row.paper_noc,
            row.paper_all
        ));
    }
    s
}

/// The classes of the per-class rows' runs, most pixels first, with the
/// mean pixel count of a run.
fn classes(runs: &[RunFigures]) -> Vec<(String, u64)> {
    let mut counts: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    let rows: Vec<usize> = PER_CLASS_COMPARISONS
        .iter()
        .flat_map(|&(a, b)| [a, b])
        .collect();
    for r in runs.iter().filter(|r| rows.contains(&r.row)) {
        for (c, (_, px)) in &r.per_class {
            counts.entry(c).or_default().push(*px);
        }
    }
    let mut classes: Vec<(String, u64)> = counts
        .into_iter()
        .map(|(c, v)| (c.to_string(), v.iter().sum::<u64>() / v.len() as u64))
        .collect();
    classes.sort_by_key(|c| std::cmp::Reverse(c.1));
    classes
}

fn per_class_table(runs: &[RunFigures], seeds: usize) -> String {
    let mut rows: Vec<usize> = PER_CLASS_COMPARISONS
        .iter()
        .flat_map(|&(a, b)| [a, b])
        .collect();
    rows.sort();
    rows.dedup();
    let mut s = format!(
        "| class | pixels a run | {} | {} |\n|{}\n",
        rows.iter()
            .map(|r| format!("row {r}"))
            .collect::<Vec<_>>()
            .join(" | "),
        PER_CLASS_COMPARISONS
            .iter()
            .map(|(a, b)| format!("{a} → {b} (95 % CI) | better"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(2 + rows.len() + 2 * PER_CLASS_COMPARISONS.len())
    );
    for (class, pixels) in classes(runs) {
        let of = |r: &RunFigures| r.class_d1(&class);
        let means: Vec<String> = rows
            .iter()
            .map(|&row| mean_cell(&row_values(runs, row, of), seeds))
            .collect();
        let diffs: Vec<String> = PER_CLASS_COMPARISONS
            .iter()
            .map(|&(a, b)| match compare(runs, a, b, of, None) {
                Some(p) => format!("{} | {}", difference_cell(&p.difference), sign_cell(&p)),
                None => "— | —".into(),
            })
            .collect();
        s.push_str(&format!(
            "| {class} | {pixels} | {} | {} |\n",
            means.join(" | "),
            diffs.join(" | ")
        ));
    }
    s
}

/// `ablation.md`.
pub fn markdown(runs: &[RunFigures], setup: &Setup) -> String {
    let seeds = setup.seeds.len();
    let mut s = String::from("# Loss ablation (the paper's table 2)\n\n");
    s.push_str(&format!(
        "Data: {}; {} steps a run; seeds {} ({}); D1 raw (no post-processing) on {}. \
         The paper's figures are its KITTI 2015 ones (training set, no pretraining): \
         for the direction of each change, not its size.\n\n",
        setup.data,
        setup.steps,
        setup
            .seeds
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        setup.varied.describe(),
        setup.validation
    ));
    s.push_str("## Paired differences\n\n");
    s.push_str(
        "Row with more terms − row with fewer, seed by seed (within a seed both rows see the \
         same scenes and start from the same weights), in percentage points of D1: the mean \
         over the seeds with its 95 % Student-t interval, and in how many seeds the row with \
         more terms had the lower (better) D1. Negative: the added terms help. \"meas. s.e.\": \
         the standard error of one seed's D1-all difference from its validation pairs alone \
         (root mean square over the seeds), the part of the spread that more validation \
         pairs would remove.\n\n",
    );
    s.push_str(&paired_table(runs));
    s.push_str("\n## Each row\n\n");
    s.push_str(
        "D1 in %, mean ± standard deviation over the seeds (n: how many seeds a cell \
         averages, where fewer than all or one); the standard error of one run's D1-all \
         from its validation pairs (median over the row's runs); mean S: L_s's semantic \
         weight exp(−mean_c|∂²e|) averaged over the validation pairs' left embeddings at \
         their own resolution and the runs (1: an embedding without edges).\n\n",
    );
    s.push_str(&rows_table(runs, seeds));
    s.push_str("\n## D1 within each class (the paper's table 3)\n\n");
    s.push_str(
        "D1-all within each class in %, mean ± standard deviation over the seeds, and the \
         paired differences of rows 2 (without L_s and L_seg), 4 (with L_s) and 6 (with \
         both), as above.\n\n",
    );
    s.push_str(&per_class_table(runs, seeds));
    s
}

/// One comparison's interval as a series: a vertical line from the low to
/// the high end of the interval, crossed at the mean; a single seed only
/// the crossing.
fn interval_series(name: String, x: f64, p: &Paired) -> Series {
    let m = p.difference.mean;
    let h = p.difference.half_width.unwrap_or(0.0);
    let tick = 0.15;
    Series {
        name,
        points: vec![
            (x, m - h),
            (x, m),
            (x - tick, m),
            (x + tick, m),
            (x, m),
            (x, m + h),
        ],
    }
}

/// `ablation.png`: for D1-all and D1-noc, each comparison's mean paired
/// difference (the crossing) and its 95 % interval (the vertical line),
/// comparison k drawn between the x ticks k − 1 and k, and the zero line.
pub fn write_chart(runs: &[RunFigures], path: &Path) -> Result<(), crate::Error> {
    let metrics: [(&str, Figure); 2] = [("D1-all", d1_all), ("D1-noc", d1_noc)];
    let panels: Vec<Panel> = metrics
        .iter()
        .map(|(name, value)| {
            let mut series: Vec<Series> = COMPARISONS
                .iter()
                .enumerate()
                .filter_map(|(k, &(from, to))| {
                    let p = compare(runs, from, to, value, None)?;
                    let label = format!(
                        "{from}->{to} {}",
                        terms_added(row(from), row(to)).replace('−', "-")
                    );
                    Some(interval_series(label, k as f64 + 0.5, &p))
                })
                .collect();
            series.push(Series {
                name: "zero".into(),
                points: vec![(0.0, 0.0), (COMPARISONS.len() as f64, 0.0)],
            });
            Panel {
                title: format!(
                    "{name}: row with more terms - row with fewer, mean over seeds and 95% interval"
                ),
                y_label: "difference in D1 (points)".into(),
                x_axis: XAxis::Unnumbered("comparison (named in the legend)".into()),
                series,
                log_y: false,
            }
        })
        .collect();
    save_png(&panels, path)
}

#[cfg(test)]
mod tests {
    use super::super::measure::PairCounts;
    use super::super::Seeds;
    use super::*;

    fn run(row: usize, seed: u64, all: f64, pole: f64) -> RunFigures {
        let px = 1000;
        RunFigures {
            row,
            seeds: Seeds {
                index: seed,
                data: seed,
                init: seed,
            },
            losses: ROWS[row - 1].losses.into(),
            d1_all: Some(all),
            d1_noc: Some(all / 2.0),
            d1_all_se: Some(0.004),
            d1_noc_se: Some(0.002),
            epe: Some(1.0),
            miou: None,
            validation: "40 pairs".into(),
            pairs: vec![PairCounts {
                name: "p".into(),
                all: ((all * px as f64).round() as u64, px),
                noc: ((all / 2.0 * px as f64).round() as u64, px),
            }],
            per_class: [("pole".to_string(), ((pole * 100.0).round() as u64, 100))].into(),
            semantic_weight: Some(0.5),
        }
    }

    fn setup(seeds: &[u64]) -> Setup {
        Setup {
            data: "synthetic".into(),
            steps: 100,
            seeds: seeds.to_vec(),
            varied: Varied::Both,
            validation: "40 pairs".into(),
        }
    }

    #[test]
    fn the_table_leads_with_the_paired_differences() {
        let runs = [
            run(2, 0, 0.10, 0.30),
            run(2, 1, 0.20, 0.50),
            run(4, 0, 0.08, 0.45),
            run(4, 1, 0.19, 0.47),
            run(6, 0, 0.06, 0.20),
        ];
        let md = markdown(&runs, &setup(&[0, 1]));
        let paired = md.find("## Paired differences").unwrap();
        assert!(paired < md.find("## Each row").unwrap(), "{md}");
        // 2 → 4: −2 and −1 points: mean −1.5, t(0.975, 1) · 0.7071 / √2 = 6.353.
        assert!(
            md.contains("| 2 → 4 | +ref.s | 2 | -1.50 [-7.85, +4.85] | 2 of 2 |"),
            "{md}"
        );
        // 4 → 6 has seed 0 only: one seed, no interval.
        assert!(
            md.contains("| 4 → 6 | +seg | 1 | -2.00 (n = 1) | 1 of 1 |"),
            "{md}"
        );
        assert!(md.contains("| 1 → 5 | "), "{md}");
        // Row 2: 10 % and 20 %: mean 15, sample sd 7.07; row 6 one seed.
        assert!(md.contains("| 15.00 ± 7.07 |"), "{md}");
        assert!(md.contains("| 6.00 (n = 1) |"), "{md}");
        assert!(!md.contains("± 0.00"), "{md}");
        assert!(md.contains("| 7.04 | 8.60 |"), "{md}");
        // Pole: rows 2, 4, 6 at 30/50, 45/47, 20 %; 2 → 4 per seed +15,
        // −3: mean +6, sd √162, t(0.975, 1) · √162 / √2 = 114.36.
        assert!(
            md.contains(
                "| pole | 100 | 40.00 ± 14.14 | 46.00 ± 1.41 | 20.00 (n = 1) \
                 | +6.00 [-108.36, +120.36] | 1 of 2 | -25.00 (n = 1) | 1 of 1 | -10.00 (n = 1) | 1 of 1 |"
            ),
            "{md}"
        );
    }

    #[test]
    fn a_row_with_a_run_without_d1_says_how_many_seeds_it_averages() {
        let mut runs = vec![
            run(2, 0, 0.10, 0.3),
            run(2, 1, 0.20, 0.3),
            run(2, 2, 0.30, 0.3),
        ];
        runs[2].d1_all = None;
        let md = markdown(&runs, &setup(&[0, 1, 2]));
        assert!(md.contains("| 15.00 ± 7.07 (n = 2) |"), "{md}");
    }
}

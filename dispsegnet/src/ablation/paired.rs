//! Rows compared seed by seed: within one seed two rows see the same
//! scenes and start from the same weights, so the difference of their D1
//! is measured on each seed, and its mean over the seeds has a Student-t
//! interval.

use std::collections::BTreeMap;

use super::stats::{difference_standard_error, Counts, MeanInterval};
use super::RunFigures;

/// One comparison of two rows over the seeds both have a figure for.
#[derive(Clone, Debug, PartialEq)]
pub struct Paired {
    /// Mean over the seeds of (row `to` − row `from`), in percentage
    /// points, with its 95 % interval: negative where the row with more
    /// terms has the lower (better) D1.
    pub difference: MeanInterval,
    /// Seeds where row `to` is better (lower), and where it is worse.
    pub better: usize,
    pub worse: usize,
    /// The root mean square over the seeds of one seed's difference's
    /// standard error from its validation pairs alone (percentage points);
    /// None where the pair counts are not there to compute it.
    pub measurement_se: Option<f64>,
}

/// The per-pair counts of a figure of a run.
pub type PairCountsOf = dyn Fn(&RunFigures) -> Vec<Counts>;

/// A figure of a run (0..1), where it has one.
pub type Figure = fn(&RunFigures) -> Option<f64>;

/// Row `to` against row `from` in the figure `value` (0..1) returns;
/// `counts`, where given, the per-pair counts of that figure, for the
/// measurement's standard error. None where no seed has both rows.
pub fn compare(
    runs: &[RunFigures],
    from: usize,
    to: usize,
    value: impl Fn(&RunFigures) -> Option<f64>,
    counts: Option<&PairCountsOf>,
) -> Option<Paired> {
    let of_row = |row: usize| -> BTreeMap<u64, &RunFigures> {
        runs.iter()
            .filter(|r| r.row == row && value(r).is_some())
            .map(|r| (r.seeds.index, r))
            .collect()
    };
    let (a, b) = (of_row(from), of_row(to));
    let both: Vec<(&RunFigures, &RunFigures)> = a
        .iter()
        .filter_map(|(seed, ra)| Some((*ra, *b.get(seed)?)))
        .collect();
    let diffs: Vec<f64> = both
        .iter()
        .map(|(ra, rb)| 100.0 * (value(rb).unwrap() - value(ra).unwrap()))
        .collect();
    let difference = MeanInterval::of(&diffs)?;
    let measurement_se = counts.and_then(|counts| {
        let se: Option<Vec<f64>> = both
            .iter()
            .map(|(ra, rb)| {
                let same_pairs = ra
                    .pairs
                    .iter()
                    .map(|p| &p.name)
                    .eq(rb.pairs.iter().map(|p| &p.name));
                if !same_pairs {
                    return None;
                }
                difference_standard_error(&counts(ra), &counts(rb)).map(|s| 100.0 * s)
            })
            .collect();
        let se = se?;
        Some((se.iter().map(|s| s * s).sum::<f64>() / se.len() as f64).sqrt())
    });
    Some(Paired {
        difference,
        better: diffs.iter().filter(|d| **d < 0.0).count(),
        worse: diffs.iter().filter(|d| **d > 0.0).count(),
        measurement_se,
    })
}

/// D1-all of a run, and its per-pair counts.
pub fn d1_all(r: &RunFigures) -> Option<f64> {
    r.d1_all
}

pub fn d1_all_counts(r: &RunFigures) -> Vec<Counts> {
    r.pairs.iter().map(|p| p.all).collect()
}

/// D1-noc of a run, and its per-pair counts.
pub fn d1_noc(r: &RunFigures) -> Option<f64> {
    r.d1_noc
}

pub fn d1_noc_counts(r: &RunFigures) -> Vec<Counts> {
    r.pairs.iter().map(|p| p.noc).collect()
}

#[cfg(test)]
mod tests {
    use super::super::measure::PairCounts;
    use super::super::{Seeds, ROWS};
    use super::*;

    /// A run of `row` and seed `seed` with D1-all `all` (in %) from two
    /// pairs of 100 pixels each, the outliers split between them (the
    /// first has the smaller half).
    fn run(row: usize, seed: u64, all: f64) -> RunFigures {
        let outliers = (2.0 * all).round() as u64;
        let pairs = vec![
            PairCounts {
                name: "a".into(),
                all: (outliers / 2, 100),
                noc: (0, 100),
            },
            PairCounts {
                name: "b".into(),
                all: (outliers - outliers / 2, 100),
                noc: (0, 100),
            },
        ];
        RunFigures {
            row,
            seeds: Seeds {
                index: seed,
                data: seed,
                init: seed,
            },
            losses: ROWS[row - 1].losses.into(),
            d1_all: Some(all / 100.0),
            d1_noc: Some(0.0),
            d1_all_se: None,
            d1_noc_se: None,
            epe: None,
            miou: None,
            validation: "two pairs".into(),
            pairs,
            per_class: BTreeMap::new(),
            semantic_weight: None,
        }
    }

    #[test]
    fn rows_are_compared_seed_by_seed() {
        // Row 2: 10, 12, 11 %; row 4: 9, 11.5, 11.5 %: differences −1,
        // −0.5, +0.5 points; seed 3 has row 2 only and is left out.
        let runs = [
            run(2, 0, 10.0),
            run(2, 1, 12.0),
            run(2, 2, 11.0),
            run(2, 3, 30.0),
            run(4, 0, 9.0),
            run(4, 1, 11.5),
            run(4, 2, 11.5),
        ];
        let p = compare(&runs, 2, 4, d1_all, None).unwrap();
        assert_eq!(p.difference.n, 3);
        assert!((p.difference.mean + 1.0 / 3.0).abs() < 1e-9, "{p:?}");
        // t(0.975, 2) · sd / √3, sd = √(7/12).
        let half = 4.302_652_730 * (7.0f64 / 12.0).sqrt() / 3f64.sqrt();
        assert!(
            (p.difference.half_width.unwrap() - half).abs() < 1e-6,
            "{p:?}"
        );
        assert_eq!((p.better, p.worse), (2, 1));
        assert_eq!(p.measurement_se, None);
        // No seed with both rows: nothing to compare.
        assert_eq!(compare(&runs, 2, 6, d1_all, None), None);
        // The same pairs: each seed's difference has a measurement SE.
        // Seed 0: 10+10 against 9+9 outliers, no spread between the pairs:
        // 0. Seeds 1 and 2: 12+12 or 11+11 against 11+12: per-pair
        // contributions ∓0.005, SE √(5e-5 / 2) = 0.5 points. RMS: √(1/6).
        let se = compare(&runs, 2, 4, d1_all, Some(&d1_all_counts))
            .unwrap()
            .measurement_se
            .unwrap();
        assert!((se - (1.0f64 / 6.0).sqrt()).abs() < 1e-9, "{se}");
        // Other pairs: no paired SE.
        let mut other = runs.clone();
        other[4].pairs[0].name = "c".into();
        let se = compare(&other, 2, 4, d1_all, Some(&d1_all_counts)).unwrap();
        assert_eq!(se.measurement_se, None);
    }
}

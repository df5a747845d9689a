//! The paper's loss-ablation experiment: its six rows (which loss terms
//! each trains on), the comparisons between rows it makes, the figures of
//! each run, and the tables and chart `ablation` writes from them.

pub mod measure;
pub mod paired;
pub mod report;
pub mod runs;
pub mod stats;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::loss::LossSet;
use measure::{d1, total, Measurement, PairCounts};
use stats::{d1_standard_error, Counts};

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

impl Row {
    pub fn loss_set(&self) -> LossSet {
        self.losses.parse().expect("the rows name known terms")
    }

    /// The row of this number (1 to 6).
    pub fn numbered(number: usize) -> Option<&'static Row> {
        ROWS.iter().find(|r| r.number == number)
    }

    /// The run folder of this row and seeds under the ablation's folder:
    /// `row2-seed3` where one seed moves both, else `row2-data0-init3`.
    pub fn folder(&self, seeds: &Seeds) -> String {
        if seeds.data == seeds.init {
            format!("row{}-seed{}", self.number, seeds.init)
        } else {
            format!("row{}-data{}-init{}", self.number, seeds.data, seeds.init)
        }
    }
}

/// The comparisons of rows the paper makes, fewer terms → more terms:
/// L_s added (2 → 4), L_seg added (4 → 6), both (2 → 6), the refinement
/// stage with L_s added to L_seg (3 → 6), and L_seg with the refined terms
/// against the initial ones alone (1 → 5).
pub const COMPARISONS: [(usize, usize); 5] = [(2, 4), (4, 6), (2, 6), (3, 6), (1, 5)];

/// The comparisons of the paper's per-class table (rows 2, 4 and 6).
pub const PER_CLASS_COMPARISONS: [(usize, usize); 3] = [(2, 4), (4, 6), (2, 6)];

/// The two seeds of one run: the scene set's (which pairs are generated,
/// so also which are validated on) and the initialisation's (initial
/// weights, the order and crops of the training samples).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Seeds {
    /// The number that pairs runs across rows (the one the ablation steps).
    pub index: u64,
    pub data: u64,
    pub init: u64,
}

/// Which seed the ablation steps over its seed numbers; the other is held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Varied {
    /// Seed s: scenes s and initialisation s (one seed moves both).
    Both,
    /// Scenes held at this seed; the initialisation is seed s.
    Init { data: u64 },
    /// Initialisation held at this seed; the scenes are seed s.
    Data { init: u64 },
}

impl Varied {
    /// The seeds of seed number `index`.
    pub fn seeds(self, index: u64) -> Seeds {
        let (data, init) = match self {
            Varied::Both => (index, index),
            Varied::Init { data } => (data, index),
            Varied::Data { init } => (index, init),
        };
        Seeds { index, data, init }
    }

    /// For a reader of the table.
    pub fn describe(self) -> String {
        match self {
            Varied::Both => "seed s sets both the scene set and the initialisation".into(),
            Varied::Init { data } => {
                format!("the scene set held at seed {data}, seed s sets the initialisation")
            }
            Varied::Data { init } => {
                format!("the initialisation held at seed {init}, seed s sets the scene set")
            }
        }
    }
}

/// A term-set difference in words: `+ref.s`, `+ref.p +ref.c −init.r`.
pub fn terms_added(from: &Row, to: &Row) -> String {
    let (a, b) = (from.loss_set(), to.loss_set());
    let added = b
        .iter()
        .filter(|t| !a.contains(*t))
        .map(|t| format!("+{}", t.name()));
    let removed = a
        .iter()
        .filter(|t| !b.contains(*t))
        .map(|t| format!("−{}", t.name()));
    added.chain(removed).collect::<Vec<_>>().join(" ")
}

/// What one finished run measured on its validation pairs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunFigures {
    pub row: usize,
    pub seeds: Seeds,
    pub losses: String,
    /// D1 (0..1) over all and over non-occluded pixels, and the standard
    /// error of each over the validation pairs.
    pub d1_all: Option<f64>,
    pub d1_noc: Option<f64>,
    pub d1_all_se: Option<f64>,
    pub d1_noc_se: Option<f64>,
    pub epe: Option<f64>,
    pub miou: Option<f64>,
    /// Which pairs it was measured on, and their counts.
    pub validation: String,
    pub pairs: Vec<PairCounts>,
    /// D1 counts (outliers, pixels) within each class present.
    pub per_class: BTreeMap<String, Counts>,
    /// The mean of L_s's semantic weight on the validation pairs (see
    /// [`Measurement::semantic_weight`]).
    pub semantic_weight: Option<f64>,
}

impl RunFigures {
    pub fn new(row: &Row, seeds: Seeds, m: &Measurement) -> RunFigures {
        let all: Vec<Counts> = m.pairs.iter().map(|p| p.all).collect();
        let noc: Vec<Counts> = m.pairs.iter().map(|p| p.noc).collect();
        RunFigures {
            row: row.number,
            seeds,
            losses: row.losses.to_string(),
            d1_all: d1(total(all.iter().copied())),
            d1_noc: d1(total(noc.iter().copied())),
            d1_all_se: d1_standard_error(&all),
            d1_noc_se: d1_standard_error(&noc),
            epe: m.epe,
            miou: m.miou,
            validation: m.source.clone(),
            pairs: m.pairs.clone(),
            per_class: m.per_class.clone(),
            semantic_weight: m.semantic_weight,
        }
    }

    /// D1 within a class (0..1), where the class has pixels.
    pub fn class_d1(&self, class: &str) -> Option<f64> {
        self.per_class.get(class).and_then(|&c| d1(c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_the_papers() {
        let sets: Vec<LossSet> = ROWS.iter().map(Row::loss_set).collect();
        assert_eq!(sets[5], LossSet::all());
        assert!(!sets[0].has_refinement() && !sets[2].has_refinement());
        assert!(sets[4].iter().all(|t| !t.name().starts_with("init.")));
        let row = |n| Row::numbered(n).unwrap();
        assert_eq!(terms_added(row(2), row(4)), "+ref.s");
        assert_eq!(terms_added(row(4), row(6)), "+seg");
        // Every comparison goes to the row with more terms.
        for (a, b) in COMPARISONS {
            assert!(row(b).loss_set().iter().count() > row(a).loss_set().iter().count());
        }
    }

    #[test]
    fn folders_name_the_seeds_that_differ() {
        let row = Row::numbered(4).unwrap();
        assert_eq!(row.folder(&Varied::Both.seeds(3)), "row4-seed3");
        assert_eq!(
            row.folder(&Varied::Init { data: 0 }.seeds(3)),
            "row4-data0-init3"
        );
        assert_eq!(
            row.folder(&Varied::Data { init: 7 }.seeds(3)),
            "row4-data3-init7"
        );
    }
}

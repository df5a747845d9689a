//! The loss terms as the paper's ablation table names them: `init.p`,
//! `init.c`, `init.r` (photometric, consistency and regularisation on
//! D_init), `ref.p`, `ref.c`, `ref.s` (photometric, consistency and
//! smoothness on the refined D) and `seg` (segmentation). A run trains on
//! a set of them; without any `ref.*` term there is no refinement stage.

use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{Stage, Term};
use crate::Error;

/// One column of the paper's loss table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum TableTerm {
    /// `init.p`: L_p on D_init.
    InitPhotometric,
    /// `init.c`: L_c on D_init.
    InitConsistency,
    /// `init.r`: L_r on D_init.
    InitRegularisation,
    /// `ref.p`: L_p on the refined D.
    RefPhotometric,
    /// `ref.c`: L_c on the refined D.
    RefConsistency,
    /// `ref.s`: L_s on the refined D.
    RefSmoothness,
    /// `seg`: L_seg.
    Segmentation,
}

impl TableTerm {
    /// In the paper's column order.
    pub const ALL: [TableTerm; 7] = [
        TableTerm::InitPhotometric,
        TableTerm::InitConsistency,
        TableTerm::InitRegularisation,
        TableTerm::RefPhotometric,
        TableTerm::RefConsistency,
        TableTerm::RefSmoothness,
        TableTerm::Segmentation,
    ];

    /// The column's name, e.g. `init.p`.
    pub fn name(self) -> &'static str {
        match self {
            TableTerm::InitPhotometric => "init.p",
            TableTerm::InitConsistency => "init.c",
            TableTerm::InitRegularisation => "init.r",
            TableTerm::RefPhotometric => "ref.p",
            TableTerm::RefConsistency => "ref.c",
            TableTerm::RefSmoothness => "ref.s",
            TableTerm::Segmentation => "seg",
        }
    }

    /// Every term's name, in the paper's column order.
    pub fn names() -> [&'static str; 7] {
        TableTerm::ALL.map(TableTerm::name)
    }

    /// The stage and loss of a stage term; None for `seg`.
    pub fn stage_term(self) -> Option<(Stage, Term)> {
        Some(match self {
            TableTerm::InitPhotometric => (Stage::Init, Term::Photometric),
            TableTerm::InitConsistency => (Stage::Init, Term::Consistency),
            TableTerm::InitRegularisation => (Stage::Init, Term::Regularisation),
            TableTerm::RefPhotometric => (Stage::Refined, Term::Photometric),
            TableTerm::RefConsistency => (Stage::Refined, Term::Consistency),
            TableTerm::RefSmoothness => (Stage::Refined, Term::Smoothness),
            TableTerm::Segmentation => return None,
        })
    }
}

/// A set of table terms, written `init.p,init.c,...` (in the paper's
/// order, whatever order it was given in).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LossSet(BTreeSet<TableTerm>);

impl Default for LossSet {
    /// All seven terms: the paper's full model.
    fn default() -> Self {
        LossSet::all()
    }
}

impl LossSet {
    /// All seven terms.
    pub fn all() -> LossSet {
        LossSet(TableTerm::ALL.into_iter().collect())
    }

    /// The set of these terms.
    pub fn of(terms: &[TableTerm]) -> LossSet {
        LossSet(terms.iter().copied().collect())
    }

    /// Whether the set trains on `t`.
    pub fn contains(&self, t: TableTerm) -> bool {
        self.0.contains(&t)
    }

    /// No term at all (a run refuses it).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The terms, in the paper's column order.
    pub fn iter(&self) -> impl Iterator<Item = TableTerm> + '_ {
        self.0.iter().copied()
    }

    /// Drop a term.
    pub fn remove(&mut self, t: TableTerm) {
        self.0.remove(&t);
    }

    /// Whether the network has its refinement stage: some `ref.*` term
    /// trains it. Without one D = D_init and L_seg warps with D_init.
    pub fn has_refinement(&self) -> bool {
        self.iter()
            .any(|t| matches!(t.stage_term(), Some((Stage::Refined, _))))
    }

    /// The set the shorthand flags leave of `self`: `--no-smoothness`
    /// drops `ref.s`, `--no-segmentation` drops `seg`, `--no-refine` drops
    /// every `ref.*` term (and with them the refinement stage).
    pub fn without(mut self, no_smoothness: bool, no_segmentation: bool, no_refine: bool) -> Self {
        if no_smoothness || no_refine {
            self.remove(TableTerm::RefSmoothness);
        }
        if no_refine {
            self.remove(TableTerm::RefPhotometric);
            self.remove(TableTerm::RefConsistency);
        }
        if no_segmentation {
            self.remove(TableTerm::Segmentation);
        }
        self
    }
}

impl fmt::Display for LossSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self.iter().map(TableTerm::name).collect();
        f.write_str(&names.join(","))
    }
}

impl FromStr for LossSet {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        let mut set = BTreeSet::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let term = TableTerm::ALL
                .into_iter()
                .find(|t| t.name() == part)
                .ok_or_else(|| Error::UnknownLossTerm(part.to_string()))?;
            set.insert(term);
        }
        Ok(LossSet(set))
    }
}

impl Serialize for LossSet {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for LossSet {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_parse_and_print_in_the_papers_order() {
        let s: LossSet = "seg, ref.s,init.p".parse().unwrap();
        assert_eq!(s.to_string(), "init.p,ref.s,seg");
        assert_eq!(
            LossSet::all().to_string(),
            "init.p,init.c,init.r,ref.p,ref.c,ref.s,seg"
        );
        assert_eq!("".parse::<LossSet>().unwrap(), LossSet::of(&[]));
        let e = "init.p,ref.x".parse::<LossSet>().unwrap_err().to_string();
        assert!(e.contains("ref.x") && e.contains("ref.s"), "{e}");
    }

    #[test]
    fn each_shorthand_is_the_set_it_means() {
        let all = LossSet::all;
        let parse = |s: &str| s.parse::<LossSet>().unwrap();
        assert_eq!(
            all().without(true, false, false),
            parse("init.p,init.c,init.r,ref.p,ref.c,seg")
        );
        assert_eq!(
            all().without(false, true, false),
            parse("init.p,init.c,init.r,ref.p,ref.c,ref.s")
        );
        assert_eq!(
            all().without(false, false, true),
            parse("init.p,init.c,init.r,seg")
        );
        assert!(!all().without(false, false, true).has_refinement());
        assert!(parse("ref.c").has_refinement());
        assert!(!parse("init.p,seg").has_refinement());
    }
}

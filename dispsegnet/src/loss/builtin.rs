//! The built-in terms of SPEC §4 as [`LossTerm`]s, one per name
//! (`<stage>.<loss>.<view>`, `segmentation.<view>`). The reconstructions
//! of a stage are computed once per evaluation and shared by its
//! photometric and consistency terms (through the [`LossCache`]); the
//! smoothness terms' left-right weights are the cache's constants.

use autograd::Var;
use tensor::{Tensor, View};

use super::term::{LossCache, LossTerm};
use super::terms::{
    consistency, photometric, regularisation, segmentation_part, smoothness, smoothness_weight,
};
use super::{segmentation_name, term_name, view_name, LossInputs, Stage, Term};
use crate::model::{Outputs, ViewOutputs};

#[derive(Clone, Copy, Debug)]
enum Part {
    Stage(Stage, Term, View),
    Segmentation(View),
}

/// One built-in term.
pub(super) struct Builtin {
    name: String,
    part: Part,
}

const VIEWS: [View; 2] = [View::Left, View::Right];

fn other(v: View) -> View {
    match v {
        View::Left => View::Right,
        View::Right => View::Left,
    }
}

/// The sign of the warp that brings the other view into `v`.
fn sign(v: View) -> f64 {
    match v {
        View::Left => -1.0,
        View::Right => 1.0,
    }
}

fn stage_disp(v: &ViewOutputs, stage: Stage) -> &Var {
    match stage {
        Stage::Init => &v.disp_init,
        Stage::Refined => &v.disp,
    }
}

fn image(batch: &LossInputs, v: View) -> Var {
    Var::constant(match v {
        View::Left => batch.left.clone(),
        View::Right => batch.right.clone(),
    })
}

/// I_L' = warp(I_R, D_L, −1) or I_R' = warp(I_L, D_R, +1).
fn once(cache: &mut LossCache, o: &Outputs, b: &LossInputs, stage: Stage, v: View) -> Var {
    cache.shared(
        &format!("{}.reconstructed.{}", stage.name(), view_name(v)),
        |_| image(b, other(v)).warp(stage_disp(o.view(v), stage), sign(v)),
    )
}

/// I_L'' = warp(I_R', D_L, −1) or I_R'' = warp(I_L', D_R, +1).
fn twice(cache: &mut LossCache, o: &Outputs, b: &LossInputs, stage: Stage, v: View) -> Var {
    let key = format!("{}.reconstructed_twice.{}", stage.name(), view_name(v));
    cache.shared(&key, |cache| {
        once(cache, o, b, stage, other(v)).warp(stage_disp(o.view(v), stage), sign(v))
    })
}

impl Builtin {
    /// Every built-in term, stage terms first.
    fn all() -> Vec<Builtin> {
        let mut all = Vec::new();
        for stage in [Stage::Init, Stage::Refined] {
            for term in Term::ALL {
                for v in VIEWS {
                    all.push(Builtin {
                        name: term_name(stage, term, v),
                        part: Part::Stage(stage, term, v),
                    });
                }
            }
        }
        for v in VIEWS {
            all.push(Builtin {
                name: segmentation_name(v),
                part: Part::Segmentation(v),
            });
        }
        all
    }

    /// The built-in term of this name.
    pub fn named(name: &str) -> Option<Builtin> {
        Builtin::all().into_iter().find(|b| b.name == name)
    }

    /// Every built-in term's name.
    pub fn names() -> Vec<String> {
        Builtin::all().into_iter().map(|b| b.name).collect()
    }
}

impl LossTerm for Builtin {
    fn name(&self) -> &str {
        &self.name
    }

    fn compute(&self, o: &Outputs, b: &LossInputs, cache: &mut LossCache) -> Var {
        match self.part {
            Part::Stage(stage, term, v) => {
                let d = stage_disp(o.view(v), stage);
                match term {
                    Term::Photometric => photometric(&image(b, v), &once(cache, o, b, stage, v)),
                    Term::Consistency => consistency(&image(b, v), &twice(cache, o, b, stage, v)),
                    Term::Regularisation => regularisation(d, &image(b, v)),
                    Term::Smoothness => {
                        let seen = stage_disp(o.view(other(v)), stage);
                        let w = cache
                            .constant(&self.name, || smoothness_weight(d, &seen.warp(d, sign(v))));
                        smoothness(d, &w, &o.view(v).embedding_lo)
                    }
                }
            }
            Part::Segmentation(v) => match &b.labels {
                Some(labels) => {
                    segmentation_part(v, &o.left.logits, &o.right.logits, &o.left.disp, labels)
                }
                None => {
                    let like = o.left.logits.value();
                    Var::constant(Tensor::zeros_on(&[], like.dtype(), like.device()))
                }
            },
        }
    }
}

//! What the network returns.

use autograd::Var;
use tensor::{Tensor, View};

use crate::Error;

/// The outputs by name, `<output>.<view>`: output `disp_init`, `disp`,
/// `logits`, `embedding` or `embedding_lo`, view `left` or `right`.
pub const OUTPUT_NAMES: [&str; 10] = [
    "disp_init.left",
    "disp.left",
    "logits.left",
    "embedding.left",
    "embedding_lo.left",
    "disp_init.right",
    "disp.right",
    "logits.right",
    "embedding.right",
    "embedding_lo.right",
];

/// The network's outputs for one view, at the input's resolution but for
/// `embedding_lo`.
#[derive(Clone)]
pub struct ViewOutputs {
    /// Soft-argmin disparity D_init, `N×1×H×W`, in pixels.
    pub disp_init: Var,
    /// Refined disparity D, `N×1×H×W` (D_init when refinement is off).
    pub disp: Var,
    /// Class logits, `N×classes×H×W`.
    pub logits: Var,
    /// Embedding, `N×E×H×W`.
    pub embedding: Var,
    /// The embedding before its resize, at 1/8 of the padded input
    /// (`N×E×H'/8×W'/8`, H' and W' rounded up to multiples of 64, as the
    /// PyTorch peer returns it): the smoothness loss reads its semantic
    /// edges here (SPEC §4, revision 2).
    pub embedding_lo: Var,
}

/// Both views' outputs.
#[derive(Clone)]
pub struct Outputs {
    /// The left view's.
    pub left: ViewOutputs,
    /// The right view's.
    pub right: ViewOutputs,
}

impl Outputs {
    /// Outputs made of given disparities, to check a loss term on its own
    /// (without a network): `disp_init` and `disp` of each view are its
    /// disparity (`N×1×H×W`, pixels); the logits (`N×19×H×W`), the
    /// embedding (`N×1×H×W`) and `embedding_lo` (`N×1×⌈H/8⌉×⌈W/8⌉`, each
    /// side at least 3, which the smoothness terms' second differences
    /// need) are zero. [`Outputs::with`] sets any of them.
    ///
    /// ```
    /// use autograd::{gradcheck_named, GradcheckOptions, Var};
    /// use dispsegnet::loss::{photometric, LossInputs};
    /// use dispsegnet::model::Outputs;
    /// use tensor::{DType, Rng, Tensor};
    ///
    /// let mut rng = Rng::new(0);
    /// let mut rand = |c, lo, hi| Tensor::rand_uniform(&[1, c, 12, 16], lo, hi, DType::F64, &mut rng);
    /// let batch = LossInputs { left: rand(3, -1.0, 1.0), right: rand(3, -1.0, 1.0), labels: None };
    /// let (dl, dr) = (rand(1, 0.3, 2.7), rand(1, 0.3, 2.7));
    /// // A term that reads the refined disparities, checked into both.
    /// let term = |out: &Outputs| {
    ///     let right = Var::constant(batch.right.clone());
    ///     let left = Var::constant(batch.left.clone());
    ///     photometric(&left, &right.warp(&out.left.disp, -1.0))
    ///         .add(&out.right.disp.mean_all().square())
    /// };
    /// let report = gradcheck_named(
    ///     |v| term(&Outputs::from_disparities(&v[0], &v[1])),
    ///     &[("disp.left", dl), ("disp.right", dr)],
    ///     &GradcheckOptions::strict(),
    /// )
    /// .unwrap_or_else(|e| panic!("{e}"));
    /// assert!(report.passed());
    ///
    /// // The other outputs are zeros of the network's shapes.
    /// let d = Var::constant(Tensor::zeros(&[1, 1, 12, 16], DType::F64));
    /// let out = Outputs::from_disparities(&d, &d);
    /// assert_eq!(out.get("logits.right").unwrap().shape(), [1, 19, 12, 16]);
    /// assert!(out.with("disp.middle", d.clone()).is_err());
    /// ```
    pub fn from_disparities(left: &Var, right: &Var) -> Outputs {
        // 1/8 of the size, as the network's, but at least 3 (what the
        // smoothness terms' second differences take).
        let lo = |n: usize| n.div_ceil(8).max(3);
        let view = |disp: &Var| {
            let s = disp.shape();
            let (n, h, w) = (s[0], s[2], s[3]);
            let dtype = disp.value().dtype();
            let zeros = |shape: &[usize]| Var::constant(Tensor::zeros(shape, dtype));
            ViewOutputs {
                disp_init: disp.clone(),
                disp: disp.clone(),
                logits: zeros(&[n, 19, h, w]),
                embedding: zeros(&[n, 1, h, w]),
                embedding_lo: zeros(&[n, 1, lo(h), lo(w)]),
            }
        };
        Outputs {
            left: view(left),
            right: view(right),
        }
    }

    /// The output of this name (see [`OUTPUT_NAMES`]).
    pub fn get(&self, name: &str) -> Option<&Var> {
        let (field, view) = name.split_once('.')?;
        let v = match view {
            "left" => &self.left,
            "right" => &self.right,
            _ => return None,
        };
        Some(match field {
            "disp_init" => &v.disp_init,
            "disp" => &v.disp,
            "logits" => &v.logits,
            "embedding" => &v.embedding,
            "embedding_lo" => &v.embedding_lo,
            _ => return None,
        })
    }

    /// These outputs with the one named `name` (see [`OUTPUT_NAMES`])
    /// replaced by `value`; an unknown name is an error.
    pub fn with(mut self, name: &str, value: Var) -> Result<Outputs, Error> {
        let slot = name.split_once('.').and_then(|(field, view)| {
            let v = match view {
                "left" => &mut self.left,
                "right" => &mut self.right,
                _ => return None,
            };
            Some(match field {
                "disp_init" => &mut v.disp_init,
                "disp" => &mut v.disp,
                "logits" => &mut v.logits,
                "embedding" => &mut v.embedding,
                "embedding_lo" => &mut v.embedding_lo,
                _ => return None,
            })
        });
        *slot.ok_or_else(|| Error::UnknownOutput(name.to_string()))? = value;
        Ok(self)
    }

    /// One view's outputs.
    pub fn view(&self, v: View) -> &ViewOutputs {
        match v {
            View::Left => &self.left,
            View::Right => &self.right,
        }
    }
}

//! The census term of the example (the soft ternary census loss of
//! UnFlow), in a file of its own so that the gradient audit's mutation
//! test (`tests/audit_mutations.rs`) checks the same term.

use autograd::Var;
use dispsegnet::loss::{LossCache, LossInputs, LossTerm};
use dispsegnet::model::Outputs;

/// The census term on the refined disparities: the mean over the two views
/// of the census distance between a view and its reconstruction from the
/// other.
pub struct Census {
    /// Neighbourhood radius: 3 gives UnFlow's 7×7 patches.
    pub radius: usize,
}

impl Census {
    /// The soft ternary codes of the interior pixels of `image`
    /// (`N×3×H×W` in [−1, 1]): `N×K×(H−2r)×(W−2r)`, K = (2r+1)² − 1.
    fn codes(&self, image: &Var) -> Var {
        let r = self.radius;
        let grey = image.mean(&[1], true).affine(127.5, 127.5);
        let s = grey.shape();
        let (h, w) = (s[2] - 2 * r, s[3] - 2 * r);
        let crop = |dy: usize, dx: usize| grey.narrow(2, dy, h).narrow(3, dx, w);
        let centre = crop(r, r);
        let neighbours: Vec<Var> = (0..=2 * r)
            .flat_map(|dy| (0..=2 * r).map(move |dx| (dy, dx)))
            .filter(|&(dy, dx)| (dy, dx) != (r, r))
            .map(|(dy, dx)| crop(dy, dx))
            .collect();
        let diff = Var::cat(&neighbours.iter().collect::<Vec<_>>(), 1).sub(&centre);
        diff.div(&diff.square().add_scalar(0.81).sqrt())
    }

    /// The robust census distance of two images, averaged over pixels.
    fn distance(&self, image: &Var, reconstructed: &Var) -> Var {
        let delta = self.codes(image).sub(&self.codes(reconstructed)).square();
        let per_pixel = delta.div(&delta.add_scalar(0.1)).sum(&[1], true);
        per_pixel.square().add_scalar(1e-6).powf(0.45).mean_all()
    }
}

impl LossTerm for Census {
    fn name(&self) -> &str {
        "census"
    }

    fn compute(&self, out: &Outputs, batch: &LossInputs, _cache: &mut LossCache) -> Var {
        let left = Var::constant(batch.left.clone());
        let right = Var::constant(batch.right.clone());
        // I_L' = warp(I_R, D_L, −1), I_R' = warp(I_L, D_R, +1), as SPEC §3.
        let l = self.distance(&left, &right.warp(&out.left.disp, -1.0));
        let r = self.distance(&right, &left.warp(&out.right.disp, 1.0));
        l.add(&r).mul_scalar(0.5)
    }
}

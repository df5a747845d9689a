//! The refinement network of SPEC §2: a residual correction of D_init from
//! D_init/maxdisp and the embedding (and, beyond the SPEC, the image:
//! `ModelConfig::refine_image`).

use autograd::Var;
use layers::Conv2d;
use tensor::Rng;

use super::blocks::{Cba2d, Res2d};
use super::config::ModelConfig;

pub struct Refine {
    pub inp: Cba2d,
    pub res1: Res2d,
    pub res2: Res2d,
    pub out: Conv2d,
    maxdisp: f64,
    sees_image: bool,
}
layers::impl_module!(Refine {
    inp,
    res1,
    res2,
    out
});

impl Refine {
    pub fn new(cfg: &ModelConfig, rng: &mut Rng) -> Refine {
        let r = cfg.refine_channels;
        let image_channels = if cfg.refine_image { 3 } else { 0 };
        Refine {
            inp: Cba2d::new(1 + cfg.embed + image_channels, r, 3, 1, 1, true, rng),
            res1: Res2d::new(r, rng),
            res2: Res2d::new(r, rng),
            out: Conv2d::new(r, 1, 3, 1, 1, 1, true, rng),
            maxdisp: cfg.maxdisp as f64,
            sees_image: cfg.refine_image,
        }
    }

    /// D = D_init + out(res2(res1(inp(concat(D_init / maxdisp, embedding))))),
    /// with the view's `image` (`N×3×H×W`, as the network's input) last in
    /// the concatenation where the network sees it (else it is not read,
    /// and may be None).
    pub fn forward(&self, disp_init: &Var, embedding: &Var, image: Option<&Var>) -> Var {
        // Each map is freed once the next layer has consumed it.
        let h = {
            let scaled = disp_init / self.maxdisp;
            let mut parts = vec![&scaled, embedding];
            if self.sees_image {
                parts.push(image.expect("a refinement that sees the image is given it"));
            }
            let x = Var::cat(&parts, 1);
            let i = self.inp.forward(&x);
            drop(x);
            self.res1.forward(&i)
        };
        let h = {
            let h2 = self.res2.forward(&h);
            drop(h);
            h2
        };
        let out = self.out.forward(&h);
        drop(h);
        disp_init.add(&out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use autograd::{gradcheck_named, GradcheckOptions};
    use layers::Module;
    use tensor::{DType, Tensor};

    fn refine(sees_image: bool) -> Refine {
        let cfg = ModelConfig {
            refine_image: sees_image,
            ..ModelConfig::tiny()
        };
        let r = Refine::new(&cfg, &mut Rng::new(1));
        r.to_dtype(DType::F64);
        r.eval();
        r
    }

    fn inputs(embed: usize) -> (Var, Var, Tensor, Tensor) {
        let mut rng = Rng::new(2);
        let mut map = |c: usize| Tensor::randn(&[1, c, 6, 8], 0.0, 1.0, DType::F64, &mut rng);
        let (d, e) = (map(1).mul_scalar(20.0), map(embed));
        (Var::constant(d), Var::constant(e), map(3), map(3))
    }

    #[test]
    fn the_image_reaches_the_refinement_only_where_the_network_sees_it() {
        let embed = ModelConfig::tiny().embed;
        let (d, e, a, b) = inputs(embed);
        let with = refine(true);
        assert_eq!(with.inp.conv.weight.shape(), [8, 1 + embed + 3, 3, 3]);
        let out =
            |r: &Refine, img: &Tensor| r.forward(&d, &e, Some(&Var::constant(img.clone()))).value();
        let (wa, wb) = (out(&with, &a).to_vec_f64(), out(&with, &b).to_vec_f64());
        assert!(
            wa.iter().zip(&wb).any(|(x, y)| x != y),
            "the image changes nothing"
        );

        let without = refine(false);
        assert_eq!(without.inp.conv.weight.shape(), [8, 1 + embed, 3, 3]);
        assert_eq!(
            out(&without, &a).to_vec_f64(),
            out(&without, &b).to_vec_f64()
        );
    }

    #[test]
    fn the_refinements_gradient_into_the_image_is_right() {
        let (d, e, a, _) = inputs(ModelConfig::tiny().embed);
        let r = refine(true);
        let report = gradcheck_named(
            |v| r.forward(&d, &e, Some(&v[0])),
            &[("image", a)],
            &GradcheckOptions::default(),
        )
        .unwrap_or_else(|err| panic!("{err}"));
        assert!(report.passed(), "{report}");
    }
}

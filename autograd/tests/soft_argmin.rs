//! The fused soft argmin over upsampled levels: float64 gradcheck, and
//! agreement with the composed ops it replaces (trilinear resize of the
//! levels, softmax of the negated cost, expected level).

use autograd::{gradcheck, GradcheckOptions, Var};
use tensor::{DType, Rng, Tensor};

fn cost(shape: &[usize], seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, -2.0, 2.0, DType::F64, &mut Rng::new(seed))
}

/// Σ_d d·softmax_d(−resize(x)) from separate ops, on `N×L×H×W`.
fn composed(x: &Var, levels: usize) -> Var {
    let s = x.shape();
    let (n, h, w) = (s[0], s[2], s[3]);
    let p = x
        .unsqueeze(1)
        .resize_trilinear([levels, h, w], false)
        .squeeze(1)
        .neg()
        .softmax(1);
    let d = Tensor::arange(0.0, levels as f64, 1.0, DType::F64).reshape(&[1, 1, levels]);
    Var::constant(d)
        .matmul(&p.reshape(&[n, levels, h * w]))
        .reshape(&[n, 1, h, w])
}

#[test]
fn gradcheck_fused_soft_argmin() {
    // Upsampling by 4 (the model's ratio), by a non-integer ratio, none,
    // and a single level.
    for (shape, levels) in [
        (vec![2, 3, 2, 5], 12),
        (vec![1, 4, 3, 3], 7),
        (vec![1, 5, 2, 2], 5),
        (vec![1, 1, 2, 3], 4),
    ] {
        let x = cost(&shape, 1);
        if let Err(e) = gradcheck(
            |v: &[Var]| v[0].depth_soft_argmin(levels),
            &[x],
            &GradcheckOptions::default(),
        ) {
            panic!("shape {shape:?}, {levels} levels: {e}");
        }
    }
}

#[test]
fn fused_equals_composed_ops() {
    for (shape, levels) in [(vec![2, 6, 4, 7], 24), (vec![1, 3, 5, 2], 10)] {
        let x = cost(&shape, 2);
        let g = cost(&[shape[0], 1, shape[2], shape[3]], 3);
        let (a, b) = (Var::param(x.clone()), Var::param(x));
        let fa = a.depth_soft_argmin(levels);
        let fb = composed(&b, levels);
        let diff = |p: &Tensor, q: &Tensor| {
            p.to_vec_f64()
                .iter()
                .zip(q.to_vec_f64())
                .map(|(u, v)| (u - v).abs())
                .fold(0.0, f64::max)
        };
        assert!(diff(&fa.value(), &fb.value()) < 1e-12, "forward {shape:?}");
        fa.backward_with(&g).unwrap();
        fb.backward_with(&g).unwrap();
        assert!(
            diff(&a.grad().unwrap(), &b.grad().unwrap()) < 1e-12,
            "backward {shape:?}"
        );
    }
}

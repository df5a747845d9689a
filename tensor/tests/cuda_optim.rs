//! The fused Adam kernel against the CPU update: every operation is
//! rounded as on the CPU (no fused multiply-adds), so results are exact.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand};
use tensor::{adam_update, DType, Tensor};

#[test]
fn adam_steps_match_cpu_exactly() {
    let Some(dev) = gpu() else { return };
    for dt in [DType::F32, DType::F64] {
        for shape in [&[3usize, 5][..], &[1000, 37], &[1], &[0, 4]] {
            let mut p = rand(shape, dt, 1);
            let mut m = Tensor::zeros(shape, dt);
            let mut v = Tensor::zeros(shape, dt);
            let mut gp = p.to_device(dev);
            let mut gm = m.to_device(dev);
            let mut gv = v.to_device(dev);
            for t in 1..=5u64 {
                let g = rand(shape, dt, 10 + t).mul_scalar(0.1);
                let gg = g.to_device(dev);
                p = adam_update(&p, &g, &mut m, &mut v, t, 1e-3, 0.9, 0.999, 1e-8);
                gp = adam_update(&gp, &gg, &mut gm, &mut gv, t, 1e-3, 0.9, 0.999, 1e-8);
                let what = format!("adam {shape:?} step {t} {dt}");
                assert_eq!(gp.device(), dev);
                assert_close(&format!("{what} p"), &p, &gp, 0.0);
                assert_close(&format!("{what} m"), &m, &gm, 0.0);
                assert_close(&format!("{what} v"), &v, &gv, 0.0);
            }
        }
    }
}

/// A moment shared with another tensor is copied before the in-place
/// update, so the other tensor keeps its values.
#[test]
fn shared_moments_are_copied_first() {
    let Some(dev) = gpu() else { return };
    let p = rand(&[64], DType::F32, 3).to_device(dev);
    let g = rand(&[64], DType::F32, 4).to_device(dev);
    let mut m = rand(&[64], DType::F32, 5).to_device(dev);
    let keep = m.clone();
    let before = keep.to_vec_f64();
    let mut v = m.zeros_like();
    let _ = adam_update(&p, &g, &mut m, &mut v, 1, 1e-2, 0.9, 0.999, 1e-8);
    assert_eq!(keep.to_vec_f64(), before);
    assert_ne!(m.to_vec_f64(), before);
}

//! The fused soft argmin on CUDA against its CPU twin.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, assert_close_scaled, gpu, rand, tolerance};
use tensor::DType;

#[test]
fn soft_argmin_forward_and_backward_match_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in [DType::F32, DType::F64] {
        for (shape, levels) in [([2, 12, 9, 33], 48), ([1, 5, 4, 4], 7), ([1, 1, 3, 2], 4)] {
            let x = rand(&shape, dt, 1).mul_scalar(3.0);
            let g = rand(&[shape[0], 1, shape[2], shape[3]], dt, 2);
            let (xc, gc) = (x.to_device(dev), g.to_device(dev));
            let what = format!("{shape:?} → {levels} levels, {dt}");
            assert_close(
                &format!("forward {what}"),
                &x.depth_soft_argmin(levels),
                &xc.depth_soft_argmin(levels),
                tolerance(dt) * 10.0,
            );
            // With one input level the softmax over levels is uniform
            // whatever the cost, so the gradient is zero in exact arithmetic
            // and both sides hold rounding of terms of |g| size: compare at
            // that scale.
            let g_scale = g.to_vec_f64().iter().fold(0f64, |m, v| m.max(v.abs()));
            assert_close_scaled(
                &format!("backward {what}"),
                &x.depth_soft_argmin_backward(&g, levels),
                &xc.depth_soft_argmin_backward(&gc, levels),
                tolerance(dt) * 10.0,
                if shape[1] == 1 { g_scale } else { 1e-30 },
            );
        }
    }
}

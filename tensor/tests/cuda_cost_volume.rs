//! The cost volume (SPEC §2) on CUDA against its CPU twin.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand, tolerance};
use tensor::{DType, View};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// Features `[n, f, h, w]` and levels: the tiny and paper presets' shapes
/// scaled down (levels = maxdisp/4 at 1/4 resolution), more levels than
/// columns, one level, widths and heights of 1.
const CASES: [([usize; 4], usize); 6] = [
    ([1, 8, 4, 16], 16),
    ([2, 4, 3, 20], 12),
    ([1, 3, 2, 5], 9),
    ([1, 2, 3, 7], 1),
    ([1, 1, 1, 1], 3),
    ([2, 2, 1, 4], 4),
];

#[test]
fn cost_volume_matches_cpu_both_views_forward_and_backward() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, &(shape, levels)) in CASES.iter().enumerate() {
            let left = rand(&shape, dt, 10 + i as u64);
            let right = rand(&shape, dt, 20 + i as u64);
            let (lg, rg) = (left.to_device(dev), right.to_device(dev));
            for view in [View::Left, View::Right] {
                let name = format!("cost_volume {shape:?} L{levels} {view:?} {dt}");
                let v = left.cost_volume(&right, levels, view);
                assert_close(&name, &v, &lg.cost_volume(&rg, levels, view), 0.0);
                let g = rand(v.shape(), dt, 30 + i as u64);
                let (gl, gr) = g.cost_volume_backward(view);
                let (gl_gpu, gr_gpu) = g.to_device(dev).cost_volume_backward(view);
                assert_close(
                    &format!("{name} left gradient"),
                    &gl,
                    &gl_gpu,
                    tolerance(dt),
                );
                assert_close(
                    &format!("{name} right gradient"),
                    &gr,
                    &gr_gpu,
                    tolerance(dt),
                );
            }
        }
    }
}

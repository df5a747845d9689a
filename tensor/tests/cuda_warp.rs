//! The horizontal warp (SPEC §3) on CUDA against its CPU twin.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand, tolerance};
use tensor::{DType, Device, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// Disparities in `[lo, hi)`.
fn disparity(shape: &[usize], lo: f64, hi: f64, dt: DType, seed: u64) -> Tensor {
    rand(shape, dt, seed).affine((hi - lo) / 2.0, (hi + lo) / 2.0)
}

fn check(name: &str, img: &Tensor, disp: &Tensor, sign: f64, dev: Device) {
    let dt = img.dtype();
    let (ig, dg) = (img.to_device(dev), disp.to_device(dev));
    let y = img.warp(disp, sign);
    assert_close(name, &y, &ig.warp(&dg, sign), tolerance(dt));
    let g = rand(y.shape(), dt, 7);
    let gg = g.to_device(dev);
    assert_close(
        &format!("{name} image gradient"),
        &g.warp_backward_image(disp, sign),
        &gg.warp_backward_image(&dg, sign),
        tolerance(dt),
    );
    assert_close(
        &format!("{name} disparity gradient"),
        &img.warp_backward_disp(disp, &g, sign),
        &ig.warp_backward_disp(&dg, &gg, sign),
        tolerance(dt),
    );
}

/// The loss's warps (both signs, images and logits), disparities that
/// push samples out of the image on either side, integer disparities
/// (positions on pixel centres) and widths and heights of 1.
#[test]
fn warp_matches_cpu_forward_and_both_gradients() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, (shape, lo, hi)) in [
            ([2, 3, 8, 33], 0.0, 12.0),
            ([1, 19, 5, 40], 0.0, 30.0),
            ([1, 1, 6, 17], -25.0, 25.0),
            ([1, 2, 3, 9], 8.0, 40.0),
            ([1, 2, 1, 1], -2.0, 2.0),
            ([2, 1, 4, 2], -1.5, 1.5),
        ]
        .into_iter()
        .enumerate()
        {
            let img = rand(&shape, dt, 10 + i as u64);
            let dshape = [shape[0], 1, shape[2], shape[3]];
            let disp = disparity(&dshape, lo, hi, dt, 20 + i as u64);
            for sign in [-1.0, 1.0, 0.5] {
                check(
                    &format!("warp {shape:?} d∈[{lo},{hi}) sign {sign} {dt}"),
                    &img,
                    &disp,
                    sign,
                    dev,
                );
            }
            let whole = Tensor::from_vec(
                disp.to_vec_f64()
                    .iter()
                    .map(|v| v.round())
                    .collect::<Vec<_>>(),
                &dshape,
            )
            .to_dtype(dt);
            check(
                &format!("warp {shape:?} integer disparity {dt}"),
                &img,
                &whole,
                -1.0,
                dev,
            );
        }
    }
}

#[test]
fn warp_with_non_finite_disparities_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let img = rand(&[1, 2, 2, 9], dt, 3);
        let mut d = disparity(&[1, 1, 2, 9], 0.0, 3.0, dt, 4).to_vec_f64();
        d[2] = f64::NAN;
        d[11] = f64::INFINITY;
        d[13] = f64::NEG_INFINITY;
        let disp = Tensor::from_vec(d, &[1, 1, 2, 9]).to_dtype(dt);
        check(&format!("warp non-finite {dt}"), &img, &disp, -1.0, dev);
    }
}

#[test]
fn warp_refuses_operands_on_different_devices() {
    let Some(dev) = gpu() else { return };
    let img = rand(&[1, 1, 2, 3], DType::F32, 1).to_device(dev);
    let disp = rand(&[1, 1, 2, 3], DType::F32, 2);
    let r = std::panic::catch_unwind(|| img.warp(&disp, 1.0));
    let msg = r.expect_err("mixed devices must panic");
    let msg = msg.downcast_ref::<String>().cloned().unwrap_or_default();
    assert!(msg.contains("different devices"), "message: {msg}");
}

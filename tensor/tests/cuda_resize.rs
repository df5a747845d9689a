//! Bilinear and trilinear resizing on CUDA against the CPU twin.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand, tolerance};
use tensor::DType;

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// (input shape, output size): the model's (×2, ×4, ×8 and pyramid-pool
/// branches back to the feature size; the cost's ×4 trilinear resize),
/// then shrinking, mixed, unchanged axes and sizes of 1.
const CASES: [(&[usize], &[usize]); 14] = [
    (&[2, 3, 6, 10], &[12, 20]),
    (&[1, 4, 6, 10], &[24, 40]),
    (&[1, 2, 3, 5], &[24, 40]),
    (&[1, 3, 2, 3], &[12, 20]),
    (&[1, 1, 6, 8, 10], &[24, 32, 40]),
    (&[2, 2, 3, 4, 5], &[12, 16, 20]),
    (&[1, 2, 17, 23], &[5, 7]),
    (&[1, 2, 9, 4], &[4, 13]),
    (&[1, 2, 7, 9], &[7, 16]),
    (&[1, 1, 5, 6, 7], &[5, 3, 11]),
    (&[1, 2, 1, 1], &[5, 7]),
    (&[1, 2, 6, 5], &[1, 1]),
    (&[3, 1, 1, 9], &[4, 9]),
    (&[1, 1, 1, 1, 1], &[3, 1, 2]),
];

#[test]
fn resize_matches_cpu_forward_and_backward() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, &(shape, size)) in CASES.iter().enumerate() {
            for align in [false, true] {
                let name = format!("resize {shape:?} -> {size:?} align={align} {dt}");
                let x = rand(shape, dt, 10 + i as u64);
                let y = x.resize_linear(size, align);
                let yg = x.to_device(dev).resize_linear(size, align);
                assert_close(&name, &y, &yg, tolerance(dt) * 2.0);
                let g = rand(y.shape(), dt, 40 + i as u64);
                let gx = g.resize_linear_backward(shape, align);
                let gxg = g.to_device(dev).resize_linear_backward(shape, align);
                // A gather of up to (2·ratio)^dims terms per input element.
                assert_close(&format!("{name} backward"), &gx, &gxg, tolerance(dt) * 4.0);
            }
        }
    }
}

/// A large upsampling ratio: one input element is read by many outputs,
/// beyond the kernel's cache of innermost weights.
#[test]
fn resize_backward_with_a_large_ratio() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for align in [false, true] {
            let x = rand(&[1, 2, 2, 3], dt, 5);
            let y = x.resize_linear(&[37, 61], align);
            let g = rand(y.shape(), dt, 6);
            let gx = g.resize_linear_backward(&[1, 2, 2, 3], align);
            let gxg = g
                .to_device(dev)
                .resize_linear_backward(&[1, 2, 2, 3], align);
            assert_close(
                &format!("resize ×20 backward align={align} {dt}"),
                &gx,
                &gxg,
                tolerance(dt) * 20.0,
            );
            let yg = x.to_device(dev).resize_linear(&[37, 61], align);
            assert_close(
                &format!("resize ×20 align={align} {dt}"),
                &y,
                &yg,
                tolerance(dt) * 2.0,
            );
        }
    }
}

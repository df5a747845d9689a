//! Max and average pooling on CUDA against their CPU twins.
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand, tolerance};
use tensor::{DType, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

type Conf = (&'static [usize], [usize; 2], [usize; 2], [usize; 2]);

/// (input shape, kernel, stride, padding): the model's (trunk max pool
/// 3×3/2 pad 1, SSIM 3×3/1, pyramid pooling k×k/k), then odd sizes,
/// padding, rectangular windows and planes of size 1.
const CONFS: [Conf; 10] = [
    (&[2, 3, 17, 23], [3, 3], [2, 2], [1, 1]),
    (&[1, 2, 16, 20], [3, 3], [1, 1], [0, 0]),
    (&[1, 4, 12, 20], [2, 2], [2, 2], [0, 0]),
    (&[1, 4, 12, 20], [4, 4], [4, 4], [0, 0]),
    (&[1, 4, 12, 20], [8, 8], [8, 8], [0, 0]),
    (&[2, 2, 9, 7], [2, 3], [1, 2], [1, 1]),
    (&[1, 3, 5, 6], [4, 2], [3, 1], [2, 0]),
    (&[3, 1, 1, 1], [1, 1], [1, 1], [0, 0]),
    (&[1, 2, 1, 9], [1, 3], [1, 2], [0, 1]),
    (&[1, 1, 6, 6], [6, 6], [1, 1], [0, 0]),
];

/// Values on a coarse grid, so windows hold ties.
fn with_ties(shape: &[usize], dt: DType, seed: u64) -> Tensor {
    let v: Vec<f64> = rand(shape, dt, seed)
        .to_vec_f64()
        .iter()
        .map(|x| (x * 3.0).round())
        .collect();
    Tensor::from_vec(v, shape).to_dtype(dt)
}

#[test]
fn max_pool_matches_cpu_values_indices_and_gradients() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, &(shape, k, s, p)) in CONFS.iter().enumerate() {
            for (what, x) in [
                ("random", rand(shape, dt, 10 + i as u64)),
                ("ties", with_ties(shape, dt, 30 + i as u64)),
            ] {
                let name = format!("max_pool2d {what} {shape:?} k{k:?} s{s:?} p{p:?} {dt}");
                let (y, idx) = x.max_pool2d(k, s, p);
                let (yg, idxg) = x.to_device(dev).max_pool2d(k, s, p);
                assert_close(&name, &y, &yg, 0.0);
                assert_eq!(idx.to_vec(), idxg.to_vec(), "{name}: indices");
                let g = rand(y.shape(), dt, 50 + i as u64);
                let gx = g.max_pool2d_backward(&idx, shape, k, s, p);
                let gxg = g.to_device(dev).max_pool2d_backward(&idxg, shape, k, s, p);
                assert_close(&format!("{name} backward"), &gx, &gxg, tolerance(dt));
            }
        }
    }
}

#[test]
fn max_pool_propagates_nan_like_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let mut x = rand(&[1, 1, 6, 7], dt, 3).to_vec_f64();
        x[9] = f64::NAN;
        x[10] = f64::NAN;
        let x = Tensor::from_vec(x, &[1, 1, 6, 7]).to_dtype(dt);
        let (y, idx) = x.max_pool2d([3, 3], [2, 2], [1, 1]);
        let (yg, idxg) = x.to_device(dev).max_pool2d([3, 3], [2, 2], [1, 1]);
        assert_close(&format!("max_pool2d NaN {dt}"), &y, &yg, 0.0);
        assert_eq!(idx.to_vec(), idxg.to_vec(), "max_pool2d NaN {dt}: indices");
    }
}

#[test]
fn avg_pool_matches_cpu_with_padding_and_ceil_mode() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        for (i, &(shape, k, s, p)) in CONFS.iter().enumerate() {
            for ceil in [false, true] {
                let name = format!("avg_pool2d {shape:?} k{k:?} s{s:?} p{p:?} ceil={ceil} {dt}");
                let x = rand(shape, dt, 70 + i as u64);
                let y = x.avg_pool2d(k, s, p, ceil);
                let yg = x.to_device(dev).avg_pool2d(k, s, p, ceil);
                assert_close(&name, &y, &yg, tolerance(dt));
                let g = rand(y.shape(), dt, 90 + i as u64);
                let gx = g.avg_pool2d_backward(shape, k, s, p, ceil);
                let gxg = g.to_device(dev).avg_pool2d_backward(shape, k, s, p, ceil);
                assert_close(&format!("{name} backward"), &gx, &gxg, tolerance(dt));
            }
        }
    }
}

#[test]
fn max_pool_backward_refuses_indices_from_another_device() {
    let Some(dev) = gpu() else { return };
    let x = rand(&[1, 1, 4, 4], DType::F32, 1);
    let (y, idx) = x.max_pool2d([2, 2], [2, 2], [0, 0]);
    let g = y.to_device(dev);
    let r = std::panic::catch_unwind(|| {
        g.max_pool2d_backward(&idx, &[1, 1, 4, 4], [2, 2], [2, 2], [0, 0])
    });
    assert!(
        r.is_err(),
        "gradient on the GPU with host indices must panic"
    );
}

//! The tiled kernels against direct loops, on shapes that span several
//! tiles (tile boundaries inside output rows, uneven channel groups).

use crate::descriptors::{ConvParams, Geometry};
use crate::{DType, Rng, Tensor};

/// Direct loops over one geometry: calls `f(x index, w index, y index)` for
/// every multiply-add of the forward pass.
fn each_tap(g: &Geometry, mut f: impl FnMut(usize, usize, usize)) {
    let [od, oh, ow] = g.output;
    let [id, ih, iw] = g.input;
    let [kd, kh, kw] = g.kernel;
    for n in 0..g.batch {
        for co in 0..g.c_out {
            for ci in 0..g.c_in {
                for (oz, oy, ox) in (0..od * oh * ow).map(|p| (p / (oh * ow), p / ow % oh, p % ow))
                {
                    for (kz, ky, kx) in
                        (0..kd * kh * kw).map(|k| (k / (kh * kw), k / kw % kh, k % kw))
                    {
                        let at = |o: usize, s: usize, k: usize, d: usize, p: usize| {
                            (o * s + k * d).checked_sub(p)
                        };
                        let (Some(iz), Some(iy), Some(ix)) = (
                            at(oz, g.stride[0], kz, g.dilation[0], g.padding[0]),
                            at(oy, g.stride[1], ky, g.dilation[1], g.padding[1]),
                            at(ox, g.stride[2], kx, g.dilation[2], g.padding[2]),
                        ) else {
                            continue;
                        };
                        if iz >= id || iy >= ih || ix >= iw {
                            continue;
                        }
                        let xi = (((n * g.c_in + ci) * id + iz) * ih + iy) * iw + ix;
                        let wi = (((co * g.c_in + ci) * kd + kz) * kh + ky) * kw + kx;
                        let yi = (((n * g.c_out + co) * od + oz) * oh + oy) * ow + ox;
                        f(xi, wi, yi);
                    }
                }
            }
        }
    }
}

fn max_rel_diff(got: &Tensor, want: &[f64]) -> f64 {
    let got = got.to_vec_f64();
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-300);
    got.iter()
        .zip(want)
        .fold(0f64, |m, (a, b)| m.max((a - b).abs()))
        / scale
}

/// Forward, input gradient and weight gradient of `x ⋆ w` against the
/// direct loops, in f64 and f32.
fn compare(x_shape: &[usize], w_shape: &[usize], p: &ConvParams) {
    let mut rng = Rng::new(11);
    let x = Tensor::randn(x_shape, 0.0, 1.0, DType::F64, &mut rng);
    let w = Tensor::randn(w_shape, 0.0, 1.0, DType::F64, &mut rng);
    let g = Geometry::new("test", x_shape, w_shape, p);
    let y_shape = g.output_shape(p.spatial());
    let gy = Tensor::randn(&y_shape, 0.0, 1.0, DType::F64, &mut rng);
    let (xv, wv, gyv) = (x.to_vec_f64(), w.to_vec_f64(), gy.to_vec_f64());
    let mut y = vec![0.0; gyv.len()];
    let mut dx = vec![0.0; xv.len()];
    let mut dw = vec![0.0; wv.len()];
    each_tap(&g, |xi, wi, yi| {
        y[yi] += xv[xi] * wv[wi];
        dx[xi] += gyv[yi] * wv[wi];
        dw[wi] += gyv[yi] * xv[xi];
    });
    for (dtype, tol) in [(DType::F64, 1e-12), (DType::F32, 1e-5)] {
        let (x, w, gy) = (x.to_dtype(dtype), w.to_dtype(dtype), gy.to_dtype(dtype));
        let what = format!("{dtype} x {x_shape:?} w {w_shape:?} {p:?}");
        let e = max_rel_diff(&x.conv(&w, None, p), &y);
        assert!(e < tol, "forward {what}: {e:e}");
        let e = max_rel_diff(&gy.conv_input_grad(&w, x_shape, p), &dx);
        assert!(e < tol, "input gradient {what}: {e:e}");
        let e = max_rel_diff(&x.conv_weight_grad(&gy, w_shape, p), &dw);
        assert!(e < tol, "weight gradient {what}: {e:e}");
        // The transposed convolution is the input gradient's computation.
        let op: Vec<usize> = (0..p.spatial())
            .map(|a| x_shape[2 + a] + 2 * p.padding[a] - p.dilation[a] * (w_shape[2 + a] - 1) - 1)
            .zip(&p.stride)
            .map(|(r, s)| r % s)
            .collect();
        let e = max_rel_diff(&gy.conv_transpose(&w, None, p, &op), &dx);
        assert!(e < tol, "transposed {what}: {e:e}");
    }
}

#[test]
fn conv2d_several_tiles() {
    compare(
        &[2, 3, 70, 81],
        &[2, 3, 3, 3],
        &ConvParams::new(&[1, 1], &[1, 1], &[1, 1]),
    );
    compare(
        &[1, 3, 90, 101],
        &[4, 3, 3, 3],
        &ConvParams::new(&[1, 1], &[2, 1], &[2, 1]),
    );
    // Stride 1 with even kernels and less than "same" padding: the input
    // gradient's adjoint convolution pads each axis differently.
    compare(
        &[1, 3, 40, 50],
        &[3, 3, 2, 4],
        &ConvParams::new(&[1, 1], &[0, 1], &[1, 2]),
    );
}

#[test]
fn conv2d_strided_several_tiles() {
    compare(
        &[1, 3, 170, 141],
        &[2, 3, 4, 3],
        &ConvParams::new(&[2, 3], &[1, 2], &[1, 1]),
    );
}

#[test]
fn conv2d_pointwise_several_tiles() {
    compare(
        &[1, 3, 260, 270],
        &[2, 3, 1, 1],
        &ConvParams::new(&[1, 1], &[0, 0], &[1, 1]),
    );
}

#[test]
fn conv3d_several_tiles() {
    // Many small tiles per task, so scratch buffers are reused.
    compare(
        &[1, 16, 8, 10, 61],
        &[2, 16, 3, 3, 3],
        &ConvParams::new(&[1; 3], &[1; 3], &[1; 3]),
    );
    compare(
        &[1, 5, 9, 12, 25],
        &[3, 5, 3, 3, 3],
        &ConvParams::new(&[1; 3], &[1; 3], &[1; 3]),
    );
    compare(
        &[2, 4, 10, 13, 27],
        &[2, 4, 3, 2, 3],
        &ConvParams::new(&[2, 1, 2], &[1, 0, 2], &[1, 2, 1]),
    );
}

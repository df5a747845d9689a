//! Convolutions on CUDA against their CPU twins: forward, input, weight and
//! bias gradients and the transposed convolution, on the model's
//! configurations, in both element types, through cuDNN (where found) and
//! through the im2col + cuBLAS path.
#![cfg(feature = "cuda")]

mod common;

use std::sync::Mutex;

use common::{assert_close, gpu, rand};
use tensor::{ConvParams, DType, Device};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// The path switches are process-wide: tests that set them run one at a
/// time.
static PATHS: Mutex<()> = Mutex::new(());

/// The paths to test, each with its switch set while `f` runs.
fn for_each_path(mut f: impl FnMut(&str)) {
    let _guard = PATHS.lock().unwrap_or_else(|e| e.into_inner());
    if tensor::cuda::cudnn_available() {
        tensor::cuda::force_conv_fallback(false);
        f("cudnn");
    } else {
        eprintln!("cuDNN not found: only the im2col path is tested");
    }
    tensor::cuda::force_conv_fallback(true);
    f("im2col");
    tensor::cuda::force_conv_fallback(false);
}

/// Results are sums of c·k products in another order than the CPU's.
fn rtol(dt: DType) -> f64 {
    match dt {
        DType::F32 => 1e-4,
        DType::F64 => 1e-10,
    }
}

struct Conv {
    name: &'static str,
    input: &'static [usize],
    weight: &'static [usize],
    stride: &'static [usize],
    padding: &'static [usize],
    dilation: &'static [usize],
    bias: bool,
}

impl Conv {
    fn params(&self) -> ConvParams {
        ConvParams::new(self.stride, self.padding, self.dilation)
    }

    /// Forward and the three gradients on CPU and on `dev`, compared.
    fn check(&self, dev: Device, dt: DType, path: &str, seed: u64) {
        let p = self.params();
        let x = rand(self.input, dt, seed);
        let w = rand(self.weight, dt, seed + 1);
        let b = rand(&[self.weight[0]], dt, seed + 2);
        let b = self.bias.then_some(&b);
        let (xg, wg) = (x.to_device(dev), w.to_device(dev));
        let bg = b.map(|b| b.to_device(dev));
        let what = |op: &str| format!("{} {op} {dt} ({path})", self.name);

        let y = x.conv(&w, b, &p);
        let yg = xg.conv(&wg, bg.as_ref(), &p);
        assert_eq!(yg.device(), dev);
        assert_close(&what("forward"), &y, &yg, rtol(dt));

        let gy = rand(y.shape(), dt, seed + 3);
        let gyg = gy.to_device(dev);
        let dx = gy.conv_input_grad(&w, self.input, &p);
        let dxg = gyg.conv_input_grad(&wg, self.input, &p);
        assert_close(&what("input grad"), &dx, &dxg, rtol(dt));
        let dw = x.conv_weight_grad(&gy, self.weight, &p);
        let dwg = xg.conv_weight_grad(&gyg, self.weight, &p);
        assert_close(&what("weight grad"), &dw, &dwg, rtol(dt));
        assert_close(
            &what("bias grad"),
            &gy.conv_bias_grad(),
            &gyg.conv_bias_grad(),
            rtol(dt),
        );
    }
}

/// The model's 2-D configurations (SPEC §1; shapes of params-tiny.txt where
/// they fit a small test) and a few edge cases.
const CONV2D: &[Conv] = &[
    Conv {
        name: "3x3 pad 1 (bias)",
        input: &[2, 8, 9, 11],
        weight: &[8, 8, 3, 3],
        stride: &[1, 1],
        padding: &[1, 1],
        dilation: &[1, 1],
        bias: true,
    },
    Conv {
        name: "5x5 stride 2 pad 2",
        input: &[2, 3, 13, 10],
        weight: &[6, 3, 5, 5],
        stride: &[2, 2],
        padding: &[2, 2],
        dilation: &[1, 1],
        bias: false,
    },
    Conv {
        name: "stem 7x7 stride 2 pad 3",
        input: &[1, 3, 16, 21],
        weight: &[8, 3, 7, 7],
        stride: &[2, 2],
        padding: &[3, 3],
        dilation: &[1, 1],
        bias: false,
    },
    Conv {
        name: "1x1 (bias, classifier)",
        input: &[2, 16, 6, 7],
        weight: &[19, 16, 1, 1],
        stride: &[1, 1],
        padding: &[0, 0],
        dilation: &[1, 1],
        bias: true,
    },
    Conv {
        name: "1x1 stride 2 (shortcut)",
        input: &[2, 32, 7, 9],
        weight: &[64, 32, 1, 1],
        stride: &[2, 2],
        padding: &[0, 0],
        dilation: &[1, 1],
        bias: false,
    },
    Conv {
        name: "3x3 dilation 2 pad 2",
        input: &[2, 16, 10, 12],
        weight: &[16, 16, 3, 3],
        stride: &[1, 1],
        padding: &[2, 2],
        dilation: &[2, 2],
        bias: false,
    },
    Conv {
        name: "3x3 stride 2 dilation 2 pad 2",
        input: &[1, 4, 11, 9],
        weight: &[5, 4, 3, 3],
        stride: &[2, 2],
        padding: &[2, 2],
        dilation: &[2, 2],
        bias: true,
    },
    Conv {
        name: "3x1 mixed stride and padding",
        input: &[2, 3, 8, 5],
        weight: &[4, 3, 3, 1],
        stride: &[2, 1],
        padding: &[1, 0],
        dilation: &[1, 1],
        bias: false,
    },
];

/// The cost network's 3-D convolutions.
const CONV3D: &[Conv] = &[
    Conv {
        name: "3x3x3 pad 1 (e0)",
        input: &[1, 16, 4, 6, 7],
        weight: &[8, 16, 3, 3, 3],
        stride: &[1, 1, 1],
        padding: &[1, 1, 1],
        dilation: &[1, 1, 1],
        bias: false,
    },
    Conv {
        name: "3x3x3 pad 1 stride 2 (e1)",
        input: &[2, 8, 5, 6, 9],
        weight: &[16, 8, 3, 3, 3],
        stride: &[2, 2, 2],
        padding: &[1, 1, 1],
        dilation: &[1, 1, 1],
        bias: false,
    },
    Conv {
        name: "3x3x3 pad 1 to one channel (out, bias)",
        input: &[1, 8, 4, 5, 6],
        weight: &[1, 8, 3, 3, 3],
        stride: &[1, 1, 1],
        padding: &[1, 1, 1],
        dilation: &[1, 1, 1],
        bias: true,
    },
];

#[test]
fn conv2d_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for_each_path(|path| {
        for dt in DTYPES {
            for (i, c) in CONV2D.iter().enumerate() {
                c.check(dev, dt, path, 10 * i as u64);
            }
        }
    });
}

#[test]
fn conv3d_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for_each_path(|path| {
        for dt in DTYPES {
            for (i, c) in CONV3D.iter().enumerate() {
                c.check(dev, dt, path, 100 + 10 * i as u64);
            }
        }
    });
}

/// Transposed convolution forward and what autograd's backward computes
/// from it: the adjoint convolution's forward (input gradient) and weight
/// gradient, and the bias gradient.
fn check_transpose(
    dev: Device,
    dt: DType,
    path: &str,
    (input, weight): (&[usize], &[usize]),
    (stride, padding, output_padding): (&[usize], &[usize], &[usize]),
    bias: bool,
) {
    let s = stride.len();
    let p = ConvParams::new(stride, padding, &vec![1; s]);
    let x = rand(input, dt, 1);
    let w = rand(weight, dt, 2);
    let b = rand(&[weight[1]], dt, 3);
    let b = bias.then_some(&b);
    let (xg, wg) = (x.to_device(dev), w.to_device(dev));
    let bg = b.map(|b| b.to_device(dev));
    let what = |op: &str| format!("conv_transpose {input:?}×{weight:?} {op} {dt} ({path})");

    let y = x.conv_transpose(&w, b, &p, output_padding);
    let yg = xg.conv_transpose(&wg, bg.as_ref(), &p, output_padding);
    assert_close(&what("forward"), &y, &yg, rtol(dt));

    let gy = rand(y.shape(), dt, 4);
    let gyg = gy.to_device(dev);
    assert_close(
        &what("input grad"),
        &gy.conv(&w, None, &p),
        &gyg.conv(&wg, None, &p),
        rtol(dt),
    );
    assert_close(
        &what("weight grad"),
        &gy.conv_weight_grad(&x, weight, &p),
        &gyg.conv_weight_grad(&xg, weight, &p),
        rtol(dt),
    );
    assert_close(
        &what("bias grad"),
        &gy.conv_bias_grad(),
        &gyg.conv_bias_grad(),
        rtol(dt),
    );
}

#[test]
fn conv_transpose_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for_each_path(|path| {
        for dt in DTYPES {
            // The model's Deconv3d: 3×3×3, stride 2, padding 1, output
            // padding 1 (d3: 32 → 16 channels).
            let deconv = (
                [2usize, 2, 2].as_slice(),
                [1usize; 3].as_slice(),
                [1usize; 3].as_slice(),
            );
            check_transpose(
                dev,
                dt,
                path,
                (&[1, 32, 2, 3, 4], &[32, 16, 3, 3, 3]),
                deconv,
                false,
            );
            check_transpose(
                dev,
                dt,
                path,
                (&[2, 4, 3, 2, 5], &[4, 3, 3, 3, 3]),
                deconv,
                true,
            );
            // Without output padding, and a 2-D one.
            let plain = (
                [2usize, 2, 2].as_slice(),
                [1usize; 3].as_slice(),
                [0usize; 3].as_slice(),
            );
            check_transpose(
                dev,
                dt,
                path,
                (&[1, 3, 3, 4, 2], &[3, 5, 3, 3, 3]),
                plain,
                false,
            );
            check_transpose(
                dev,
                dt,
                path,
                (&[2, 3, 4, 5], &[3, 2, 3, 3]),
                (&[2, 2], &[1, 1], &[1, 0]),
                true,
            );
        }
    });
}

/// Problems whose column matrices exceed the im2col path's scratch, so it
/// works in groups of images, of output positions and of channels.
#[test]
fn im2col_path_splits_large_problems() {
    let Some(dev) = gpu() else { return };
    let _guard = PATHS.lock().unwrap_or_else(|e| e.into_inner());
    tensor::cuda::force_conv_fallback(true);
    let cases = [
        // 113 MB of columns per image: two images per group, then one.
        Conv {
            name: "3 images of 288×98304 columns",
            input: &[3, 32, 256, 384],
            weight: &[4, 32, 3, 3],
            stride: &[1, 1],
            padding: &[1, 1],
            dilation: &[1, 1],
            bias: true,
        },
        // 906 MB of columns for one image: tiles of positions, groups of
        // input channels.
        Conv {
            name: "1728×131072 columns",
            input: &[1, 64, 32, 64, 64],
            weight: &[4, 64, 3, 3, 3],
            stride: &[1, 1, 1],
            padding: &[1, 1, 1],
            dilation: &[1, 1, 1],
            bias: false,
        },
    ];
    for (i, c) in cases.iter().enumerate() {
        c.check(dev, DType::F32, "im2col", 500 + i as u64);
    }
    tensor::cuda::force_conv_fallback(false);
}

#[test]
fn empty_batches_give_empty_outputs_and_zero_weight_gradients() {
    let Some(dev) = gpu() else { return };
    for_each_path(|path| {
        let c = Conv {
            name: "empty batch",
            input: &[0, 3, 5, 6],
            weight: &[4, 3, 3, 3],
            stride: &[1, 1],
            padding: &[1, 1],
            dilation: &[1, 1],
            bias: true,
        };
        c.check(dev, DType::F32, path, 900);
    });
}

/// With deterministic algorithms asked for (cuDNN's fastest may use
/// atomics), repeated gradients are the same bits.
#[test]
fn deterministic_gradients_are_the_same_from_run_to_run() {
    let Some(dev) = gpu() else { return };
    for_each_path(|path| {
        tensor::cuda::set_conv_deterministic(true);
        let p = ConvParams::new(&[1, 1, 1], &[1, 1, 1], &[1, 1, 1]);
        let x = rand(&[2, 16, 6, 8, 10], DType::F32, 7).to_device(dev);
        let w = rand(&[16, 16, 3, 3, 3], DType::F32, 8).to_device(dev);
        let gy = rand(&[2, 16, 6, 8, 10], DType::F32, 9).to_device(dev);
        let runs: Vec<[Vec<f64>; 3]> = (0..2)
            .map(|_| {
                [
                    gy.conv_input_grad(&w, x.shape(), &p).to_vec_f64(),
                    x.conv_weight_grad(&gy, w.shape(), &p).to_vec_f64(),
                    gy.conv_bias_grad().to_vec_f64(),
                ]
            })
            .collect();
        for (k, name) in ["input", "weight", "bias"].iter().enumerate() {
            assert!(
                runs[0][k] == runs[1][k],
                "{name} gradient differs between runs ({path})"
            );
        }
        tensor::cuda::set_conv_deterministic(false);
    });
}

#[test]
fn tf32_switch_keeps_results_close() {
    let Some(dev) = gpu() else { return };
    for_each_path(|path| {
        let c = &CONV2D[0];
        let p = c.params();
        let x = rand(c.input, DType::F32, 11);
        let w = rand(c.weight, DType::F32, 12);
        let strict = x.conv(&w, None, &p);
        tensor::cuda::set_allow_tf32(true);
        assert!(tensor::cuda::allow_tf32());
        let fast = x.to_device(dev).conv(&w.to_device(dev), None, &p);
        tensor::cuda::set_allow_tf32(false);
        assert!(!tensor::cuda::allow_tf32());
        // TF32 keeps 10 bits of mantissa per product.
        assert_close(&format!("TF32 forward ({path})"), &strict, &fast, 1e-2);
    });
}

#[test]
fn operands_on_different_devices_panic_with_both_named() {
    let Some(dev) = gpu() else { return };
    let x = rand(&[1, 2, 5, 5], DType::F32, 1).to_device(dev);
    let w = rand(&[3, 2, 3, 3], DType::F32, 2);
    let err = std::panic::catch_unwind(|| x.conv2d(&w, None, [1, 1], [1, 1], [1, 1]))
        .expect_err("mixed devices must panic");
    let msg = err.downcast_ref::<String>().cloned().unwrap_or_default();
    assert!(
        msg.contains("different devices") && msg.contains("cuda:0") && msg.contains("cpu"),
        "unexpected message: {msg}"
    );
}

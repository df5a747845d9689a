//! Float64 gradchecks of conv2d, conv3d and conv_transpose3d: strides,
//! paddings and dilations per axis, odd sizes, kernels larger than the
//! unpadded input, batch 2, with and without bias, the 1×1 direct path, and
//! inputs spanning several tiles (fast mode).

use autograd::{gradcheck, GradcheckOptions, Var};
use tensor::{DType, Rng, Tensor};

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.0, 1.0, DType::F64, &mut Rng::new(seed))
}

fn assert_gradcheck(f: impl Fn(&[Var]) -> Var, inputs: &[Tensor], fast: bool) {
    let opts = if fast {
        GradcheckOptions {
            projections: 4,
            ..GradcheckOptions::fast()
        }
    } else {
        GradcheckOptions::default()
    };
    if let Err(e) = gradcheck(f, inputs, &opts) {
        panic!("{e}");
    }
}

/// Gradcheck of conv2d with input `x`, weight `w` and, when `bias`, a bias.
fn check2(x: &[usize], w: &[usize], bias: bool, s: [usize; 2], p: [usize; 2], d: [usize; 2]) {
    let mut inputs = vec![randn(x, 1), randn(w, 2)];
    if bias {
        inputs.push(randn(&[w[0]], 3));
    }
    let fast = x.iter().product::<usize>() > 2000;
    assert_gradcheck(|v| v[0].conv2d(&v[1], v.get(2), s, p, d), &inputs, fast);
}

fn check3(x: &[usize], w: &[usize], bias: bool, s: [usize; 3], p: [usize; 3], d: [usize; 3]) {
    let mut inputs = vec![randn(x, 4), randn(w, 5)];
    if bias {
        inputs.push(randn(&[w[0]], 6));
    }
    let fast = x.iter().product::<usize>() > 2000;
    assert_gradcheck(|v| v[0].conv3d(&v[1], v.get(2), s, p, d), &inputs, fast);
}

/// Gradcheck of conv_transpose3d (weight `C_in × C_out × k…`).
fn check_t3(x: &[usize], w: &[usize], bias: bool, s: [usize; 3], p: [usize; 3], op: [usize; 3]) {
    let mut inputs = vec![randn(x, 7), randn(w, 8)];
    if bias {
        inputs.push(randn(&[w[1]], 9));
    }
    let fast = x.iter().product::<usize>() > 1000;
    assert_gradcheck(
        |v| v[0].conv_transpose3d(&v[1], v.get(2), s, p, op),
        &inputs,
        fast,
    );
}

#[test]
fn conv2d_stride1_padding1_batch2_bias() {
    check2(&[2, 2, 5, 4], &[3, 2, 3, 3], true, [1, 1], [1, 1], [1, 1]);
}

#[test]
fn conv2d_no_padding_no_bias() {
    check2(&[2, 3, 5, 6], &[2, 3, 3, 2], false, [1, 1], [0, 0], [1, 1]);
}

#[test]
fn conv2d_stride_padding_dilation_per_axis() {
    check2(&[1, 2, 7, 9], &[2, 2, 3, 2], true, [2, 3], [1, 2], [1, 2]);
}

#[test]
fn conv2d_dilation2_padding2() {
    check2(&[2, 1, 6, 7], &[2, 1, 3, 3], false, [1, 1], [2, 2], [2, 2]);
}

#[test]
fn conv2d_stride2_7x7_padding3() {
    check2(&[1, 2, 9, 8], &[2, 2, 7, 7], false, [2, 2], [3, 3], [1, 1]);
}

#[test]
fn conv2d_kernel_larger_than_input() {
    check2(&[2, 2, 2, 3], &[2, 2, 5, 4], true, [1, 1], [2, 1], [1, 1]);
}

#[test]
fn conv2d_stride_larger_than_kernel() {
    check2(&[1, 2, 8, 7], &[3, 2, 2, 2], false, [3, 4], [1, 0], [1, 1]);
}

#[test]
fn conv2d_pointwise_batch2_bias() {
    check2(&[2, 3, 4, 5], &[4, 3, 1, 1], true, [1, 1], [0, 0], [1, 1]);
}

#[test]
fn conv2d_pointwise_strided_padded() {
    check2(&[2, 3, 5, 4], &[2, 3, 1, 1], false, [2, 1], [1, 0], [1, 1]);
}

#[test]
fn conv2d_several_tiles_fast() {
    check2(
        &[1, 2, 131, 121],
        &[3, 2, 3, 3],
        true,
        [1, 1],
        [1, 1],
        [1, 1],
    );
    check2(&[2, 3, 61, 70], &[2, 3, 3, 3], true, [2, 1], [1, 2], [1, 2]);
}

#[test]
fn conv3d_stride1_padding1_batch2_bias() {
    check3(
        &[2, 2, 3, 4, 5],
        &[2, 2, 3, 3, 3],
        true,
        [1; 3],
        [1; 3],
        [1; 3],
    );
}

#[test]
fn conv3d_stride_padding_dilation_per_axis() {
    check3(
        &[1, 2, 5, 6, 7],
        &[2, 2, 3, 2, 3],
        false,
        [2, 1, 3],
        [1, 0, 2],
        [1, 2, 1],
    );
}

#[test]
fn conv3d_dilation2_padding2() {
    check3(
        &[1, 1, 5, 5, 6],
        &[2, 1, 3, 3, 3],
        true,
        [1; 3],
        [2; 3],
        [2; 3],
    );
}

#[test]
fn conv3d_kernel_larger_than_input() {
    check3(
        &[2, 1, 2, 3, 2],
        &[2, 1, 3, 4, 5],
        false,
        [1; 3],
        [1, 1, 2],
        [1; 3],
    );
}

#[test]
fn conv3d_pointwise_bias() {
    check3(
        &[2, 3, 2, 3, 4],
        &[2, 3, 1, 1, 1],
        true,
        [1; 3],
        [0; 3],
        [1; 3],
    );
}

#[test]
fn conv3d_several_tiles_fast() {
    check3(
        &[1, 3, 20, 24, 31],
        &[2, 3, 3, 3, 3],
        true,
        [1; 3],
        [1; 3],
        [1; 3],
    );
    check3(
        &[2, 2, 13, 14, 15],
        &[3, 2, 3, 3, 3],
        false,
        [2; 3],
        [1; 3],
        [1; 3],
    );
}

#[test]
fn conv_transpose3d_stride2_padding1_output_padding1_bias() {
    check_t3(
        &[1, 3, 2, 3, 2],
        &[3, 2, 3, 3, 3],
        true,
        [2; 3],
        [1; 3],
        [1; 3],
    );
}

#[test]
fn conv_transpose3d_stride1_batch2() {
    check_t3(
        &[2, 2, 2, 3, 3],
        &[2, 3, 3, 3, 3],
        false,
        [1; 3],
        [0; 3],
        [0; 3],
    );
}

#[test]
fn conv_transpose3d_per_axis() {
    check_t3(
        &[1, 2, 3, 2, 3],
        &[2, 2, 2, 3, 3],
        true,
        [1, 2, 3],
        [0, 1, 1],
        [0, 1, 2],
    );
}

#[test]
fn conv_transpose3d_kernel_larger_than_input() {
    check_t3(
        &[2, 2, 1, 2, 2],
        &[2, 2, 3, 4, 3],
        false,
        [2; 3],
        [1; 3],
        [1, 0, 1],
    );
}

#[test]
fn conv_transpose3d_several_tiles_fast() {
    check_t3(
        &[1, 4, 8, 9, 10],
        &[4, 3, 3, 3, 3],
        true,
        [2; 3],
        [1; 3],
        [1; 3],
    );
}

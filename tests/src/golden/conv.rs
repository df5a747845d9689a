//! Golden runners of conv2d, conv3d and conv_transpose3d: the output and
//! the gradients of sum(y · gy) with respect to input, weight and bias.

use autograd::{grad, Var};
use tensor::DType;

use super::{check, kernel_tolerance, Case, Check};

/// A number argument meaning the same value on each of `N` axes.
fn axes<const N: usize>(case: &Case, key: &str) -> [usize; N] {
    [case.arg_usize(key); N]
}

pub fn run(case: &Case, dtype: DType) -> Vec<Check> {
    let tol = kernel_tolerance(dtype);
    let x = Var::param(case.get("x", dtype));
    let w = Var::param(case.get("w", dtype));
    let b = case
        .arg_bool("bias")
        .then(|| Var::param(case.get("b", dtype)));
    let y = match case.op.as_str() {
        "conv2d" => x.conv2d(
            &w,
            b.as_ref(),
            axes(case, "stride"),
            axes(case, "padding"),
            axes(case, "dilation"),
        ),
        "conv3d" => x.conv3d(
            &w,
            b.as_ref(),
            axes(case, "stride"),
            axes(case, "padding"),
            axes(case, "dilation"),
        ),
        "conv_transpose3d" => x.conv_transpose3d(
            &w,
            b.as_ref(),
            axes(case, "stride"),
            axes(case, "padding"),
            axes(case, "output_padding"),
        ),
        op => panic!("conv::run called for op {op}"),
    };
    let mut inputs = vec![&x, &w];
    inputs.extend(b.as_ref());
    let grads = grad(&y, &case.get("gy", dtype), &inputs);
    let mut checks = vec![check("y", &y.value(), &case.get("y", dtype), tol.output)];
    for (name, g) in ["grad_x", "grad_w", "grad_b"].iter().zip(grads) {
        let g = g.unwrap_or_else(|| panic!("{}: no {name}", case.path.display()));
        checks.push(check(name, &g, &case.get(name, dtype), tol.grad));
    }
    checks
}

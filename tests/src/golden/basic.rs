//! Golden runners of the foundation ops: softmax, log-softmax, leaky ReLU,
//! cross-entropy.

use autograd::{grad, Var};
use tensor::{DType, Tensor};

use super::{check, op_tolerance, Case, Check};

/// Forward `f` on `x`, then the gradient of sum(y · gy); compare both.
pub fn unary_case(case: &Case, dtype: DType, f: impl Fn(&Var) -> Var) -> Vec<Check> {
    let tol = op_tolerance(dtype);
    let x = Var::param(case.get("x", dtype));
    let y = f(&x);
    let gy = case.get("gy", dtype);
    let gx = grad(&y, &gy.reshape(y.value().shape()), &[&x])
        .remove(0)
        .expect("x gets a gradient");
    vec![
        check(
            "y",
            &y.value(),
            &case.get("y", dtype).reshape(y.value().shape()),
            tol.output,
        ),
        check("grad_x", &gx, &case.get("grad_x", dtype), tol.grad),
    ]
}

pub fn run(case: &Case, dtype: DType) -> Vec<Check> {
    match case.op.as_str() {
        "softmax" => {
            let dim = case.arg_f64("dim") as isize;
            unary_case(case, dtype, |x| x.softmax(dim))
        }
        "log_softmax" => {
            let dim = case.arg_f64("dim") as isize;
            unary_case(case, dtype, |x| x.log_softmax(dim))
        }
        "leaky_relu" => {
            let slope = case.arg_f64("slope");
            unary_case(case, dtype, |x| x.leaky_relu(slope))
        }
        "cross_entropy" => {
            let labels: Tensor = case.get("labels", dtype);
            let ignore = case.arg_usize("ignore_index");
            unary_case(case, dtype, |x| x.cross_entropy(&labels, ignore))
        }
        op => panic!("basic::run called for op {op}"),
    }
}

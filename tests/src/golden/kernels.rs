//! Golden runners of the kernel ops other than convolutions: batch-norm,
//! max and average pooling, bilinear and trilinear resizing, the warp and
//! the cost volume.

use autograd::{grad, Var};
use tensor::{DType, View};

use super::{check, kernel_tolerance, Case, Check};

/// Forward `f` on the named inputs, then the gradient of sum(y · gy) with
/// respect to each; compare `y` and every `grad_<input>`.
fn op_case(
    case: &Case,
    dtype: DType,
    inputs: &[&str],
    f: impl FnOnce(&[Var]) -> Var,
) -> Vec<Check> {
    let tol = kernel_tolerance(dtype);
    let vars: Vec<Var> = inputs
        .iter()
        .map(|n| Var::param(case.get(n, dtype)))
        .collect();
    let y = f(&vars);
    let gy = case.get("gy", dtype);
    let grads = grad(&y, &gy, &vars.iter().collect::<Vec<_>>());
    let mut checks = vec![check("y", &y.value(), &case.get("y", dtype), tol.output)];
    for (name, g) in inputs.iter().zip(grads) {
        let key = format!("grad_{name}");
        let g = g.unwrap_or_else(|| panic!("{}: no gradient for {name}", case.path.display()));
        checks.push(check(&key, &g, &case.get(&key, dtype), tol.grad));
    }
    checks
}

/// A window argument given as one number or one per axis.
fn pair(case: &Case, key: &str) -> [usize; 2] {
    match case.arg_list(key).as_slice() {
        [v] => [*v, *v],
        [a, b] => [*a, *b],
        v => panic!("{}: argument '{key}' = {v:?}", case.path.display()),
    }
}

fn batch_norm(case: &Case, dtype: DType) -> Vec<Check> {
    let tol = kernel_tolerance(dtype);
    let training = case.arg_bool("training");
    let (momentum, eps) = (case.arg_f64("momentum"), case.arg_f64("eps"));
    let rm = case.get("running_mean_in", dtype);
    let rv = case.get("running_var_in", dtype);
    let mut running = None;
    let mut checks = op_case(case, dtype, &["x", "w", "b"], |v| {
        let (y, r) = v[0].batch_norm(&v[1], &v[2], &rm, &rv, training, momentum, eps);
        running = r;
        y
    });
    // In evaluation the running statistics stay as they were.
    let (mean, var) = running.unwrap_or((rm.clone(), rv.clone()));
    checks.push(check(
        "running_mean_out",
        &mean,
        &case.get("running_mean_out", dtype),
        tol.output,
    ));
    checks.push(check(
        "running_var_out",
        &var,
        &case.get("running_var_out", dtype),
        tol.output,
    ));
    checks
}

pub fn run(case: &Case, dtype: DType) -> Vec<Check> {
    match case.op.as_str() {
        "batch_norm" => batch_norm(case, dtype),
        "max_pool2d" => {
            let (k, s, p) = (
                pair(case, "kernel"),
                pair(case, "stride"),
                pair(case, "padding"),
            );
            op_case(case, dtype, &["x"], |v| v[0].max_pool2d(k, s, p))
        }
        "avg_pool2d" | "avg_pool2d_ceil" => {
            let (k, s, p) = (
                pair(case, "kernel"),
                pair(case, "stride"),
                pair(case, "padding"),
            );
            let ceil = case.arg_bool("ceil_mode");
            op_case(case, dtype, &["x"], |v| v[0].avg_pool2d(k, s, p, ceil))
        }
        "bilinear" => {
            let size = pair(case, "size");
            let align = case.arg_bool("align_corners");
            op_case(case, dtype, &["x"], |v| v[0].resize_bilinear(size, align))
        }
        "trilinear" => {
            let size: [usize; 3] = case
                .arg_list("size")
                .try_into()
                .unwrap_or_else(|s| panic!("{}: size {s:?}", case.path.display()));
            let align = case.arg_bool("align_corners");
            op_case(case, dtype, &["x"], |v| v[0].resize_trilinear(size, align))
        }
        "warp" => {
            let sign = case.arg_f64("sign");
            // SPEC §3's warp clamps the sample to the image: grid_sample's
            // border padding, the only mode `Var::warp` has.
            let padding = case.arg_str("padding");
            assert_eq!(
                padding,
                "border",
                "{}: warp with padding '{padding}'; Var::warp pads with the border",
                case.path.display()
            );
            op_case(case, dtype, &["img", "disp"], |v| v[0].warp(&v[1], sign))
        }
        "cost_volume" => {
            let levels = case.arg_usize("levels");
            let view = if case.arg_bool("right") {
                View::Right
            } else {
                View::Left
            };
            op_case(case, dtype, &["fl", "fr"], |v| {
                v[0].cost_volume(&v[1], levels, view)
            })
        }
        op => panic!("kernels::run called for op {op}"),
    }
}

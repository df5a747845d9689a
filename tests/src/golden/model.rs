//! Golden runners of the model family: the soft argmin and SSIM
//! composites, the total loss of SPEC §4, and the whole tiny network
//! (`model_io`, with its weights from the `model_weights` file).

use std::collections::BTreeSet;

use autograd::{grad, no_grad, Var};
use dispsegnet::loss::{ssim_dist, total_loss, LossInputs, LossWeights};
use dispsegnet::model::{soft_argmin, DispSegNet, Outputs, Preset, ViewOutputs};
use layers::Module;
use tensor::{DType, Tensor};

use super::{check, load_case, op_tolerance, Case, Check, Outcome, Tolerance};

/// Through the whole network (or loss): f64 1e-8 relative, f32 1e-3.
pub fn model_tolerance(dtype: DType) -> Tolerance {
    match dtype {
        DType::F64 => Tolerance {
            output: 1e-8,
            grad: 1e-8,
        },
        DType::F32 => Tolerance {
            output: 1e-3,
            grad: 1e-3,
        },
    }
}

pub fn run(case: &Case, dtype: DType) -> Outcome {
    match case.op.as_str() {
        "soft_argmin" => Outcome::Ran(soft_argmin_case(case, dtype)),
        "ssim_dist" => Outcome::Ran(ssim_case(case, dtype)),
        "total_loss" => Outcome::Ran(total_loss_case(case, dtype)),
        "model_weights" => Outcome::Data,
        "model_io" => Outcome::Ran(model_io_case(case, dtype)),
        op => panic!("model::run called for op {op}"),
    }
}

fn soft_argmin_case(case: &Case, dtype: DType) -> Vec<Check> {
    let tol = op_tolerance(dtype);
    let c = Var::param(case.get("c", dtype));
    let y = soft_argmin(&c);
    let g = grad(&y, &case.get("gy", dtype), &[&c]).remove(0);
    vec![
        check("y", &y.value(), &case.get("y", dtype), tol.output),
        check(
            "grad_c",
            &g.expect("c gets a gradient"),
            &case.get("grad_c", dtype),
            tol.grad,
        ),
    ]
}

fn ssim_case(case: &Case, dtype: DType) -> Vec<Check> {
    let tol = op_tolerance(dtype);
    let x = Var::param(case.get("x", dtype));
    let r = Var::param(case.get("r", dtype));
    let out = ssim_dist(&x, &r);
    let gs = grad(&out, &case.get("gy", dtype), &[&x, &r]);
    vec![
        check("y", &out.value(), &case.get("y", dtype), tol.output),
        check(
            "grad_x",
            gs[0].as_ref().expect("x gets a gradient"),
            &case.get("grad_x", dtype),
            tol.grad,
        ),
        check(
            "grad_r",
            gs[1].as_ref().expect("r gets a gradient"),
            &case.get("grad_r", dtype),
            tol.grad,
        ),
    ]
}

/// The eight outputs the loss of SPEC §4 (revision 2) reads, under the
/// golden file's names; the embeddings are those at 1/8.
const LOSS_OUTPUTS: [&str; 8] = [
    "dl0", "dr0", "dl", "dr", "logl", "logr", "embl_lo", "embr_lo",
];

fn total_loss_case(case: &Case, dtype: DType) -> Vec<Check> {
    let tol = model_tolerance(dtype);
    // The losses here are SPEC §4's revision 2: a file of another revision
    // cannot agree.
    let spec = case.arg_str("spec");
    assert!(
        spec.contains("revision 2"),
        "{}: losses of '{spec}', this code implements SPEC §4 revision 2",
        case.path.display()
    );
    let v: Vec<Var> = LOSS_OUTPUTS
        .iter()
        .map(|n| Var::param(case.get(n, dtype)))
        .collect();
    let view = |d0: usize, d: usize, l: usize, e: usize| ViewOutputs {
        disp_init: v[d0].clone(),
        disp: v[d].clone(),
        logits: v[l].clone(),
        // The loss reads only the embedding at 1/8; the file has no other.
        embedding: v[e].clone(),
        embedding_lo: v[e].clone(),
    };
    let outputs = Outputs {
        left: view(0, 2, 4, 6),
        right: view(1, 3, 5, 7),
    };
    let inputs = LossInputs {
        left: case.get("left", dtype),
        right: case.get("right", dtype),
        labels: Some(case.get("labels", dtype)),
    };
    let (loss, _) = total_loss(&outputs, &inputs, &LossWeights::paper())
        .expect("the paper's terms are built-in");
    let refs: Vec<&Var> = v.iter().collect();
    let grads = grad(&loss, &loss.value().ones_like(), &refs);
    let mut checks = vec![check(
        "loss",
        &loss.value().reshape(&[1]),
        &case.get("loss", dtype),
        tol.output,
    )];
    for (name, g) in LOSS_OUTPUTS.iter().zip(grads) {
        let want = case.get(&format!("grad_{name}"), dtype);
        let got = g.unwrap_or_else(|| want.zeros_like());
        checks.push(check(&format!("grad_{name}"), &got, &want, tol.grad));
    }
    checks
}

/// The output of `o` named `<output>.<view>` as the golden file names it
/// (`embed` for the embedding, `embed_lo` for it at 1/8).
fn output_named<'a>(o: &'a Outputs, name: &str, file: &Case) -> &'a Var {
    let (field, view) = name
        .split_once('.')
        .unwrap_or_else(|| panic!("{}: bad output name '{name}'", file.path.display()));
    let v = match view {
        "left" => &o.left,
        "right" => &o.right,
        _ => panic!("{}: bad view in output name '{name}'", file.path.display()),
    };
    match field {
        "disp_init" => &v.disp_init,
        "disp" => &v.disp,
        "logits" => &v.logits,
        "embed" => &v.embedding,
        "embed_lo" => &v.embedding_lo,
        _ => panic!("{}: unknown output '{name}'", file.path.display()),
    }
}

/// The tiny network with the weights file's tensors, in `dtype`. Every
/// tensor of the file must be used and every one of the model's given.
fn load_model(case: &Case, dtype: DType) -> DispSegNet {
    let preset: Preset = case
        .arg_str("preset")
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", case.path.display()));
    let weights = load_case(&case.path.with_file_name(case.arg_str("weights")));
    assert_eq!(
        weights.arg_str("preset"),
        case.arg_str("preset"),
        "{}: weights of another preset",
        weights.path.display()
    );
    let model = DispSegNet::preset(preset, 0);
    model.to_dtype(dtype);
    let mut unused: BTreeSet<&String> = weights.tensors.keys().collect();
    for (name, p) in model.named_params() {
        p.set_value(weights.get(&name, dtype));
        unused.remove(&name);
    }
    for (name, b) in model.named_buffers() {
        b.set(weights.get(&name, dtype));
        unused.remove(&name);
    }
    assert!(
        unused.is_empty(),
        "{}: tensors the model lacks: {unused:?}",
        weights.path.display()
    );
    model
}

/// A parameter's gradient against the golden one. Where the golden
/// gradient vanishes next to the whole gradient (`cost.out.bias`: the
/// soft argmin is invariant to a constant added to the cost, so that
/// gradient is 0 and the stored value is rounding noise), the error is
/// taken relative to the norm of the whole gradient instead.
fn grad_check(name: &str, got: &Tensor, want: &Tensor, whole: f64, tol: f64) -> Check {
    if !vanishing(want, whole) {
        return check(name, got, want, tol);
    }
    let diff = got
        .to_vec_f64()
        .iter()
        .zip(want.to_vec_f64())
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    Check {
        name: format!("{name} (vanishing; error relative to the whole gradient)"),
        err: diff / whole,
        tol,
    }
}

fn norm(t: &Tensor) -> f64 {
    t.to_vec_f64().iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// A golden gradient that is rounding noise next to the whole gradient.
fn vanishing(want: &Tensor, whole: f64) -> bool {
    norm(want) < 1e-10 * whole
}

/// Norm of the whole golden gradient, the scale for vanishing parts.
fn golden_grad_norm(case: &Case) -> f64 {
    case.tensors
        .iter()
        .filter(|(n, _)| n.starts_with("train.grad."))
        .map(|(_, t)| norm(t).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// One training-mode pass of `model` on the pair: the outputs, the loss of
/// SPEC §4 and the gradient of every parameter (in `named_params` order).
fn training_pass(
    model: &DispSegNet,
    left: &Tensor,
    right: &Tensor,
    labels: Tensor,
) -> (Outputs, Var, Vec<Option<Tensor>>) {
    model.train();
    let out = model.forward(&Var::constant(left.clone()), &Var::constant(right.clone()));
    let inputs = LossInputs {
        left: left.clone(),
        right: right.clone(),
        labels: Some(labels),
    };
    let (loss, _) =
        total_loss(&out, &inputs, &LossWeights::paper()).expect("the paper's terms are built-in");
    let params = model.named_params();
    let refs: Vec<&Var> = params.iter().map(|(_, p)| p).collect();
    let grads = grad(&loss, &loss.value().ones_like(), &refs);
    (out, loss, grads)
}

/// The outputs `model_io` compares in each mode (the generator's training
/// pass stores the disparities only).
const EVAL_OUTPUTS: [&str; 5] = ["disp_init", "disp", "logits", "embed", "embed_lo"];
const TRAIN_OUTPUTS: [&str; 2] = ["disp_init", "disp"];

/// Every key a `model_io` file must hold: the outputs of both views in
/// each mode, the loss, every parameter's gradient and every running
/// statistic after the training pass, and PyTorch's float32 gradient of
/// every parameter (the float32 rule's reference). A file with one deleted would
/// otherwise check less and still pass.
fn model_io_keys(model: &DispSegNet) -> Vec<String> {
    let mut keys = Vec::new();
    for (mode, outputs) in [("eval", &EVAL_OUTPUTS[..]), ("train", &TRAIN_OUTPUTS[..])] {
        for o in outputs {
            for view in ["left", "right"] {
                keys.push(format!("{mode}.{o}.{view}"));
            }
        }
    }
    keys.push("train.loss".into());
    keys.extend(
        model
            .named_params()
            .into_iter()
            .flat_map(|(n, _)| [format!("train.grad.{n}"), format!("train32.grad.{n}")]),
    );
    keys.extend(
        model
            .named_buffers()
            .into_iter()
            .map(|(n, _)| format!("train.after.{n}")),
    );
    keys
}

/// PyTorch's own float32 error on this file: for every parameter whose
/// golden gradient does not vanish, ‖train32.grad − train.grad‖ /
/// ‖train.grad‖. In training mode batch norm's backward cancels, so a
/// float32 pass lies 1e-3 to 1e-2 from float64 whatever the
/// implementation; the golden README takes PyTorch's float32 pass on the
/// same weights and pair as the measure of what float32 can reach.
fn pytorch_f32_grad_errors(case: &Case, model: &DispSegNet) -> Vec<f64> {
    let whole = golden_grad_norm(case);
    model
        .named_params()
        .iter()
        .filter_map(|(n, _)| {
            let want = case.get(&format!("train.grad.{n}"), DType::F64);
            let torch32 = case.get(&format!("train32.grad.{n}"), DType::F64);
            (!vanishing(&want, whole)).then(|| super::rel_err(&torch32, &want))
        })
        .collect()
}

/// The worst and the median of a set of relative errors (the median of an
/// even count is the mean of the middle two).
pub fn worst_and_median(errors: &[f64]) -> (f64, f64) {
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    if n == 0 {
        return (0.0, 0.0);
    }
    let median = if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    };
    (sorted[n - 1], median)
}

/// The golden README's float32 rule for the training-mode parameter
/// gradients, from PyTorch's worst (W) and median (M) float32 errors on the
/// file: every parameter within max(1e-3, 2W), the median within
/// max(1e-3, 2M).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F32GradRule {
    pub pytorch_worst: f64,
    pub pytorch_median: f64,
}

impl F32GradRule {
    /// The floor of both tolerances: the README's whole-model 1e-3.
    const FLOOR: f64 = 1e-3;

    pub fn each(&self) -> f64 {
        Self::FLOOR.max(2.0 * self.pytorch_worst)
    }

    pub fn median(&self) -> f64 {
        Self::FLOOR.max(2.0 * self.pytorch_median)
    }
}

fn model_io_case(case: &Case, dtype: DType) -> Vec<Check> {
    let mut tol = model_tolerance(dtype);
    let model = load_model(case, dtype);
    let missing: Vec<Check> = model_io_keys(&model)
        .into_iter()
        .filter(|k| !case.has(k))
        .map(|k| Check {
            name: format!("{k} (missing from the file)"),
            err: f64::INFINITY,
            tol: tol.output,
        })
        .collect();
    if !missing.is_empty() {
        return missing;
    }
    let mut checks = Vec::new();
    let rule = (dtype == DType::F32).then(|| {
        let (worst, median) = worst_and_median(&pytorch_f32_grad_errors(case, &model));
        println!(
            "{}: PyTorch's float32 training gradients lie {median:.2e} (median) to {worst:.2e} (worst) from float64",
            case.path.display()
        );
        F32GradRule {
            pytorch_worst: worst,
            pytorch_median: median,
        }
    });
    if let Some(rule) = rule {
        tol.grad = rule.each();
    }
    let (left, right) = (case.get("left", dtype), case.get("right", dtype));
    let mut names: Vec<&String> = case.tensors.keys().collect();
    names.sort();

    model.eval();
    let eval =
        no_grad(|| model.forward(&Var::constant(left.clone()), &Var::constant(right.clone())));
    for name in names.iter().filter_map(|n| n.strip_prefix("eval.")) {
        let got = output_named(&eval, name, case).value();
        checks.push(check(
            &format!("eval.{name}"),
            &got,
            &case.get(&format!("eval.{name}"), dtype),
            tol.output,
        ));
    }

    let (train, loss, grads) = training_pass(&model, &left, &right, case.get("labels", dtype));
    let params = model.named_params();
    checks.push(check(
        "train.loss",
        &loss.value().reshape(&[1]),
        &case.get("train.loss", dtype),
        tol.output,
    ));
    let buffers = model.named_buffers();
    let grad_norm = golden_grad_norm(case);
    // Relative errors of the non-vanishing parameter gradients.
    let mut ours = Vec::new();
    for full in names.iter().filter(|n| n.starts_with("train.")) {
        let want = case.get(full, dtype);
        let name = &full["train.".len()..];
        let got: Tensor = if let Some(p) = name.strip_prefix("grad.") {
            let i = params
                .iter()
                .position(|(n, _)| n == p)
                .unwrap_or_else(|| panic!("{}: no parameter '{p}'", case.path.display()));
            grads[i].clone().unwrap_or_else(|| want.zeros_like())
        } else if let Some(b) = name.strip_prefix("after.") {
            buffers
                .iter()
                .find(|(n, _)| n == b)
                .unwrap_or_else(|| panic!("{}: no buffer '{b}'", case.path.display()))
                .1
                .get()
        } else if name == "loss" {
            continue;
        } else {
            output_named(&train, name, case).value()
        };
        if name.starts_with("grad.") {
            let c = grad_check(full, &got, &want, grad_norm, tol.grad);
            if !vanishing(&want, grad_norm) {
                ours.push(c.err);
            }
            checks.push(c);
        } else {
            checks.push(check(full, &got, &want, tol.output));
        }
    }
    if let Some(rule) = rule {
        let (worst, median) = worst_and_median(&ours);
        println!(
            "{}: ours lie {median:.2e} (median) to {worst:.2e} (worst); allowed {:.2e} and {:.2e}",
            case.path.display(),
            rule.median(),
            rule.each()
        );
        checks.push(Check {
            name: format!(
                "train.grad.* median relative error (PyTorch's float32: median {:.2e})",
                rule.pytorch_median
            ),
            err: median,
            tol: rule.median(),
        });
    }
    checks
}

#[cfg(test)]
mod tests {
    use super::{worst_and_median, F32GradRule};

    #[test]
    fn worst_and_median_of_odd_and_even_counts() {
        assert_eq!(worst_and_median(&[3e-3, 1e-3, 2e-3]), (3e-3, 2e-3));
        assert_eq!(worst_and_median(&[4.0, 1.0, 3.0, 2.0]), (4.0, 2.5));
        assert_eq!(worst_and_median(&[]), (0.0, 0.0));
    }

    #[test]
    fn the_rule_is_twice_pytorchs_error_above_the_floor() {
        let rule = F32GradRule {
            pytorch_worst: 5.75e-3,
            pytorch_median: 2e-4,
        };
        assert_eq!(rule.each(), 1.15e-2);
        // Twice the median is under the floor: the floor holds.
        assert_eq!(rule.median(), 1e-3);
    }
}

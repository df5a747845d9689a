//! Gradient audit of the whole model: a float64 gradcheck (central
//! differences against the analytic gradient, fast mode by default) of
//! the total loss with respect to chosen parameters or chosen outputs.
//!
//! The losses treat some values as constants (the smoothness terms'
//! left-right weights); the audit holds them at their values at the point
//! it checks, so the numeric derivative is that of the function whose
//! gradient the code computes.
//!
//! The model must be in float64 (`Module::to_dtype(DType::F64)`) and so
//! must the inputs. Batch-norm runs in whatever mode the model is in; in
//! training mode every evaluation updates the running statistics, so they
//! are put back (with the parameters) when the audit ends.
//!
//! An audit fails with [`Error::AuditEmpty`], [`Error::AuditUnknownName`],
//! [`Error::AuditNotFloat64`] or, where the gradients disagree,
//! [`Error::AuditMismatch`].

use autograd::{
    grad, gradcheck, gradcheck_named, no_grad, GradcheckError, GradcheckOptions, Location, Var,
};
use layers::Module;
use tensor::{DType, Tensor};

use crate::loss::{Loss, LossCache, LossInputs};
use crate::model::{DispSegNet, Outputs, ViewOutputs};
use crate::Error;

/// The output names an audit accepts: `<output>.<view>` with output
/// `disp_init`, `disp`, `logits` or `embedding_lo` (the embedding at 1/8,
/// which the loss reads) and view `left` or `right`.
pub const OUTPUT_NAMES: [&str; 8] = [
    "disp_init.left",
    "disp.left",
    "logits.left",
    "embedding_lo.left",
    "disp_init.right",
    "disp.right",
    "logits.right",
    "embedding_lo.right",
];

fn output_slot<'a>(o: &'a mut Outputs, name: &str) -> Option<&'a mut Var> {
    let (field, view) = name.split_once('.')?;
    let v: &mut ViewOutputs = match view {
        "left" => &mut o.left,
        "right" => &mut o.right,
        _ => return None,
    };
    Some(match field {
        "disp_init" => &mut v.disp_init,
        "disp" => &mut v.disp,
        "logits" => &mut v.logits,
        "embedding_lo" => &mut v.embedding_lo,
        _ => return None,
    })
}

fn check_f64(what: &str, t: &Tensor) -> Result<(), Error> {
    if t.dtype() == DType::F64 {
        Ok(())
    } else {
        Err(Error::AuditNotFloat64(what.to_string(), t.dtype()))
    }
}

fn check_inputs(inputs: &LossInputs) -> Result<(), Error> {
    check_f64("the left image", &inputs.left)?;
    check_f64("the right image", &inputs.right)
}

/// `"name"`, or `"name[i, j, …]"` for an element in full mode.
fn locate(names: &[String], sizes: &[Vec<usize>], e: &GradcheckError) -> String {
    let worst = e
        .report()
        .and_then(|r| r.failures().next())
        .and_then(|i| i.worst.as_ref());
    let Some((Location::Element { input, .. }, _)) = worst else {
        return if names.len() <= 3 {
            format!("{} (a random projection)", names.join(", "))
        } else {
            format!("the {} parameters given (a random projection)", names.len())
        };
    };
    let flat = input[0];
    let mut start = 0;
    for (name, shape) in names.iter().zip(sizes) {
        let n: usize = shape.iter().product();
        if flat < start + n {
            let idx = tensor::shape::strides(shape)
                .iter()
                .zip(shape)
                .map(|(s, d)| ((flat - start) / s) % d)
                .collect::<Vec<_>>();
            return format!("{name}{idx:?}");
        }
        start += n;
    }
    names.join(", ")
}

/// Gradcheck of the total loss with respect to the parameters named in
/// `names` (dotted, as `Module::named_params` gives them), seen as one
/// flat vector: in fast mode each projection costs one forward and
/// backward pass and two forward passes, however many parameters.
pub fn audit_params(
    model: &DispSegNet,
    inputs: &LossInputs,
    loss: &Loss,
    names: &[&str],
    opts: &GradcheckOptions,
) -> Result<(), Error> {
    if names.is_empty() {
        return Err(Error::AuditEmpty);
    }
    check_inputs(inputs)?;
    let all = model.named_params();
    let mut params = Vec::new();
    for &name in names {
        let p = all
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p.clone())
            .ok_or_else(|| Error::AuditUnknownName(name.to_string()))?;
        check_f64(name, &p.value())?;
        params.push(p);
    }
    let saved: Vec<Tensor> = params.iter().map(|p| p.value()).collect();
    let buffers: Vec<Tensor> = model.named_buffers().iter().map(|(_, b)| b.get()).collect();
    let shapes: Vec<Vec<usize>> = saved.iter().map(|t| t.shape().to_vec()).collect();
    let flat = Tensor::cat(
        &saved
            .iter()
            .map(|t| t.reshape(&[t.numel()]))
            .collect::<Vec<_>>()
            .iter()
            .collect::<Vec<_>>(),
        0,
    );
    let left = Var::constant(inputs.left.clone());
    let right = Var::constant(inputs.right.clone());
    let mut cache = LossCache::default();
    no_grad(|| {
        let outputs = model.forward(&left, &right);
        loss.compute_with(&outputs, inputs, &mut cache)
    });
    let weights = loss.weights();

    let loss_of = |x: &[Var]| -> Var {
        let v = x[0].value();
        let mut start = 0;
        for (p, shape) in params.iter().zip(&shapes) {
            let n: usize = shape.iter().product();
            p.set_value(v.narrow(0, start, n).reshape(shape));
            start += n;
        }
        let outputs = model.forward(&left, &right);
        let total = loss
            .compute_with(&outputs, inputs, &mut cache.constants_only())
            .total(&weights);
        let value = total.value();
        let wrt = params.clone();
        // Link the flat input to the model's own parameters: the backward
        // of this op is the backward of the whole network.
        Var::from_op("audit_params", value, &[&x[0]], move |g| {
            let refs: Vec<&Var> = wrt.iter().collect();
            let gs = grad(&total, g, &refs);
            let parts: Vec<Tensor> = gs
                .into_iter()
                .zip(&wrt)
                .map(|(g, p)| {
                    let n = p.value().numel();
                    g.map(|g| g.reshape(&[n]))
                        .unwrap_or_else(|| Tensor::zeros(&[n], DType::F64))
                })
                .collect();
            vec![Some(Tensor::cat(&parts.iter().collect::<Vec<_>>(), 0))]
        })
    };
    let result = gradcheck(loss_of, &[flat], opts);
    for (p, t) in params.iter().zip(saved) {
        p.set_value(t);
    }
    for ((_, b), t) in model.named_buffers().iter().zip(buffers) {
        b.set(t);
    }
    let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    result.map(|_| ()).map_err(|source| Error::AuditMismatch {
        location: locate(&names, &shapes, &source),
        source,
    })
}

/// Gradcheck of the total loss with respect to the outputs named in
/// `names` (see [`OUTPUT_NAMES`]), the other outputs held at the values
/// the model gives.
pub fn audit_outputs(
    model: &DispSegNet,
    inputs: &LossInputs,
    loss: &Loss,
    names: &[&str],
    opts: &GradcheckOptions,
) -> Result<(), Error> {
    if names.is_empty() {
        return Err(Error::AuditEmpty);
    }
    check_inputs(inputs)?;
    let buffers: Vec<Tensor> = model.named_buffers().iter().map(|(_, b)| b.get()).collect();
    let fixed = no_grad(|| {
        model.forward(
            &Var::constant(inputs.left.clone()),
            &Var::constant(inputs.right.clone()),
        )
    });
    for ((_, b), t) in model.named_buffers().iter().zip(buffers) {
        b.set(t);
    }
    let mut start = Vec::new();
    for &name in names {
        let mut probe = fixed.clone();
        let t = output_slot(&mut probe, name)
            .ok_or_else(|| Error::AuditUnknownName(name.to_string()))?
            .value();
        check_f64(name, &t)?;
        start.push(t);
    }
    let mut cache = LossCache::default();
    no_grad(|| loss.compute_with(&fixed, inputs, &mut cache));
    let weights = loss.weights();
    let loss_of = |x: &[Var]| -> Var {
        let mut o = fixed.clone();
        for (&name, v) in names.iter().zip(x) {
            *output_slot(&mut o, name).expect("names checked above") = v.clone();
        }
        loss.compute_with(&o, inputs, &mut cache.constants_only())
            .total(&weights)
    };
    let named: Vec<(&str, Tensor)> = names.iter().copied().zip(start).collect();
    gradcheck_named(loss_of, &named, opts)
        .map(|_| ())
        .map_err(|source| Error::AuditMismatch {
            location: match source.report().and_then(|r| r.failures().next()) {
                Some(i) => match &i.worst {
                    Some((Location::Element { input, .. }, _)) => format!("{}{input:?}", i.name),
                    _ => format!("{} (a random projection)", i.name),
                },
                None => "the inputs".to_string(),
            },
            source,
        })
}

//! Golden runner of the optimiser: Adam (`adam-0`), three steps from given
//! gradients, checking the parameters after each step and the moments after
//! the last. Float64 within 1e-12 relative (the layers issue's bar).

use autograd::Var;
use layers::Adam;
use tensor::DType;

use super::{check, op_tolerance, Case, Check};

fn tolerance(dtype: DType) -> f64 {
    match dtype {
        DType::F64 => 1e-12,
        DType::F32 => op_tolerance(DType::F32).output,
    }
}

pub fn run(case: &Case, dtype: DType) -> Vec<Check> {
    let tol = tolerance(dtype);
    let n = (0..).take_while(|i| case.has(&format!("p0.{i}"))).count();
    assert!(n > 0, "{}: no parameter p0.0", case.path.display());
    let params: Vec<(String, Var)> = (0..n)
        .map(|i| {
            (
                i.to_string(),
                Var::param(case.get(&format!("p0.{i}"), dtype)),
            )
        })
        .collect();
    let mut opt = Adam::new(params.clone(), case.arg_f64("lr"))
        .with_betas(case.arg_f64("beta1"), case.arg_f64("beta2"))
        .with_eps(case.arg_f64("eps"));
    let steps = case.arg_usize("steps");
    let mut checks = Vec::new();
    for s in 1..=steps {
        opt.zero_grad();
        for (i, (_, p)) in params.iter().enumerate() {
            p.set_grad(Some(case.get(&format!("grad{s}.{i}"), dtype)));
        }
        opt.step();
        for (i, (_, p)) in params.iter().enumerate() {
            let name = format!("p{s}.{i}");
            checks.push(check(&name, &p.value(), &case.get(&name, dtype), tol));
        }
    }
    for i in 0..n {
        let st = &opt.state()[&i.to_string()];
        for (what, t) in [("m", &st.m), ("v", &st.v)] {
            let name = format!("{what}{steps}.{i}");
            checks.push(check(&name, t, &case.get(&name, dtype), tol));
        }
    }
    checks
}

//! Numeric audit of gradients: float64 central differences against the
//! analytic vector-Jacobian products, with PyTorch's defaults.

use tensor::{DType, Rng, Tensor};

use crate::{grad, no_grad, Var};

#[derive(Clone, Debug)]
pub struct GradcheckOptions {
    /// Perturbation of central differences.
    pub eps: f64,
    pub atol: f64,
    pub rtol: f64,
    /// Check random projections vᵀJu instead of the full Jacobian (for
    /// inputs too large to perturb one element at a time).
    pub fast: bool,
    /// Random projections per input in fast mode.
    pub projections: usize,
    pub seed: u64,
}

impl Default for GradcheckOptions {
    fn default() -> Self {
        GradcheckOptions {
            eps: 1e-6,
            atol: 1e-5,
            rtol: 1e-3,
            fast: false,
            projections: 2,
            seed: 0,
        }
    }
}

impl GradcheckOptions {
    pub fn fast() -> Self {
        GradcheckOptions {
            fast: true,
            ..Default::default()
        }
    }
}

/// The worst mismatch found.
#[derive(Clone, Debug, PartialEq)]
pub struct GradcheckError {
    /// Which input (position in the slice given to `gradcheck`).
    pub input: usize,
    /// Multi-index of the input element (full mode); None for a projection.
    pub input_index: Option<Vec<usize>>,
    /// Multi-index of the output element (full mode).
    pub output_index: Option<Vec<usize>>,
    pub analytic: f64,
    pub numeric: f64,
    pub message: String,
}

impl std::fmt::Display for GradcheckError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "gradcheck failed for input {}", self.input)?;
        match (&self.input_index, &self.output_index) {
            (Some(i), Some(o)) => write!(f, " at element {i:?} (output element {o:?})")?,
            _ => write!(f, " along a random projection vᵀJu")?,
        }
        write!(
            f,
            ": analytic {:.10e}, numeric {:.10e} (difference {:.3e}){}",
            self.analytic,
            self.numeric,
            (self.analytic - self.numeric).abs(),
            if self.message.is_empty() {
                String::new()
            } else {
                format!("; {}", self.message)
            }
        )
    }
}

impl std::error::Error for GradcheckError {}

fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for d in (0..shape.len()).rev() {
        idx[d] = i % shape[d].max(1);
        i /= shape[d].max(1);
    }
    idx
}

fn eval(f: &dyn Fn(&[Var]) -> Var, inputs: &[Tensor]) -> Vec<f64> {
    no_grad(|| {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::constant(t.clone())).collect();
        f(&vars).value().to_vec_f64()
    })
}

fn with_element(t: &Tensor, i: usize, delta: f64) -> Tensor {
    let mut v = t.to_vec_f64();
    v[i] += delta;
    Tensor::from_vec(v, t.shape())
}

fn with_direction(t: &Tensor, u: &[f64], scale: f64) -> Tensor {
    let v: Vec<f64> = t
        .to_vec_f64()
        .iter()
        .zip(u)
        .map(|(a, b)| a + scale * b)
        .collect();
    Tensor::from_vec(v, t.shape())
}

/// Analytic gradients of `Σ v ⊙ f(inputs)` with respect to every input.
fn analytic_vjp(f: &dyn Fn(&[Var]) -> Var, inputs: &[Tensor], v: &Tensor) -> Vec<Vec<f64>> {
    let vars: Vec<Var> = inputs.iter().map(|t| Var::param(t.clone())).collect();
    let y = f(&vars);
    let refs: Vec<&Var> = vars.iter().collect();
    let gs = if y.requires_grad() {
        grad(&y, &v.reshape(y.value().shape()), &refs)
    } else {
        vec![None; vars.len()]
    };
    gs.into_iter()
        .zip(inputs)
        .map(|(g, t)| {
            g.map(|g| g.to_vec_f64())
                .unwrap_or_else(|| vec![0.0; t.numel()])
        })
        .collect()
}

/// Check the gradients of `f` at `inputs` (which must be float64) against
/// central differences. Every input is checked; constants can be captured
/// by the closure. Returns the worst mismatch on failure.
pub fn gradcheck(
    f: impl Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<(), GradcheckError> {
    for (i, t) in inputs.iter().enumerate() {
        if t.dtype() != DType::F64 {
            return Err(GradcheckError {
                input: i,
                input_index: None,
                output_index: None,
                analytic: f64::NAN,
                numeric: f64::NAN,
                message: format!("input {i} is {}; gradcheck needs float64 inputs", t.dtype()),
            });
        }
    }
    if opts.fast {
        fast_check(&f, inputs, opts)
    } else {
        full_check(&f, inputs, opts)
    }
}

fn close(a: f64, n: f64, opts: &GradcheckOptions) -> bool {
    (a - n).abs() <= opts.atol + opts.rtol * n.abs()
}

fn full_check(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<(), GradcheckError> {
    let y0 = eval(f, inputs);
    let out_shape = no_grad(|| {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::constant(t.clone())).collect();
        f(&vars).value().shape().to_vec()
    });
    let m = y0.len();
    // Analytic Jacobian rows, one backward pass per output element.
    let mut rows: Vec<Vec<Vec<f64>>> = Vec::with_capacity(m);
    for j in 0..m {
        let mut e = vec![0.0; m];
        e[j] = 1.0;
        rows.push(analytic_vjp(f, inputs, &Tensor::from_vec(e, &[m])));
    }
    let mut worst: Option<(f64, GradcheckError)> = None;
    for (k, t) in inputs.iter().enumerate() {
        for i in 0..t.numel() {
            let mut perturbed: Vec<Tensor> = inputs.to_vec();
            perturbed[k] = with_element(t, i, opts.eps);
            let plus = eval(f, &perturbed);
            perturbed[k] = with_element(t, i, -opts.eps);
            let minus = eval(f, &perturbed);
            for (j, row) in rows.iter().enumerate() {
                let numeric = (plus[j] - minus[j]) / (2.0 * opts.eps);
                let analytic = row[k][i];
                if !close(analytic, numeric, opts) {
                    let excess = (analytic - numeric).abs() - opts.atol - opts.rtol * numeric.abs();
                    if worst
                        .as_ref()
                        .is_none_or(|(w, _)| excess > *w || excess.is_nan())
                    {
                        worst = Some((
                            excess,
                            GradcheckError {
                                input: k,
                                input_index: Some(unravel(i, t.shape())),
                                output_index: Some(unravel(j, &out_shape)),
                                analytic,
                                numeric,
                                message: String::new(),
                            },
                        ));
                    }
                }
            }
        }
    }
    worst.map_or(Ok(()), |(_, e)| Err(e))
}

fn fast_check(
    f: &dyn Fn(&[Var]) -> Var,
    inputs: &[Tensor],
    opts: &GradcheckOptions,
) -> Result<(), GradcheckError> {
    let mut rng = Rng::new(opts.seed);
    let m = eval(f, inputs).len();
    for _ in 0..opts.projections.max(1) {
        let v: Vec<f64> = (0..m).map(|_| rng.next_f64() * 2.0 - 1.0).collect();
        let grads = analytic_vjp(f, inputs, &Tensor::from_vec(v.clone(), &[m]));
        for (k, t) in inputs.iter().enumerate() {
            let mut u: Vec<f64> = (0..t.numel()).map(|_| rng.next_normal()).collect();
            let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
            u.iter_mut().for_each(|x| *x /= norm);
            let analytic: f64 = grads[k].iter().zip(&u).map(|(a, b)| a * b).sum();
            let mut perturbed: Vec<Tensor> = inputs.to_vec();
            perturbed[k] = with_direction(t, &u, opts.eps);
            let plus = eval(f, &perturbed);
            perturbed[k] = with_direction(t, &u, -opts.eps);
            let minus = eval(f, &perturbed);
            let numeric: f64 = plus
                .iter()
                .zip(&minus)
                .zip(&v)
                .map(|((p, q), w)| w * (p - q) / (2.0 * opts.eps))
                .sum();
            if !close(analytic, numeric, opts) {
                return Err(GradcheckError {
                    input: k,
                    input_index: None,
                    output_index: None,
                    analytic,
                    numeric,
                    message: String::new(),
                });
            }
        }
    }
    Ok(())
}

//! `audit`: gradient audits from the command line, in float64 against
//! central differences.
//!
//! `audit --preset tiny` (or `--checkpoint FILE`) checks each loss term's
//! gradient into the network outputs it reads and each parameter's
//! gradient of the total loss, on a generated pair; `audit op NAME` checks
//! one op family on random inputs (`--order 2`: its second derivative,
//! by gradgradcheck). One table on stdout, `--json FILE` for
//! a machine; exit status 0 when every check passes, 1 when one fails, 2
//! on bad usage. `--precision f32` prints instead how far the float32
//! gradients of the same checks lie from the float64 ones.

mod ops;
mod table;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, Result};
use autograd::{grad, GradcheckOptions, Tolerance, Var};
use clap::{Args, Parser, Subcommand, ValueEnum};
use dispsegnet::audit::{
    audit_function, audit_params, audit_second_order, audit_terms, param_gradients, term_gradients,
    Check,
};
use dispsegnet::loss::{Loss, LossInputs, LossWeights};
use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::train::checkpoints::read_saved_run;
use dispsegnet::train::parse_size;
use layers::Module;
use tensor::{DType, Rng, Tensor};

use table::{Distance, Table};

#[derive(Parser, Debug)]
#[command(
    about = "Gradient audits in float64 against central differences: the loss terms and parameters of DispSegNet, or one op family",
    after_help = ops::listing(),
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// The network: a preset at its initialisation from --seed.
    #[arg(long, default_value = "tiny", conflicts_with = "checkpoint")]
    preset: Preset,
    /// The network: a checkpoint of `train` (its loss terms and weights
    /// come with it) or a PyTorch state_dict (the paper's loss).
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Parameters whose gradient of the total loss is checked:
    /// comma-separated globs over the dotted names (`*` any text, `?` one
    /// character), e.g. 'refine.*,seg.classifier.*'; '' checks none.
    #[arg(long, default_value = "*", value_name = "GLOBS")]
    params: String,
    /// Loss terms checked, and summed into the total loss: comma-separated
    /// globs over the term names (e.g. 'ref.*,segmentation.left'); ''
    /// checks none (the total then has every term).
    #[arg(long, default_value = "*", value_name = "GLOBS")]
    terms: String,
    /// Size of the generated stereo pair, HxW.
    #[arg(long, default_value = "64x128", value_parser = parse_size)]
    size: (usize, usize),
    #[command(flatten)]
    common: Common,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check one op family on random float64 inputs (the names are listed
    /// below).
    Op {
        #[arg(value_parser = clap::builder::PossibleValuesParser::new(ops::OPS.iter().map(|o| o.name)))]
        name: String,
        /// The shape of each input in turn, e.g. --shape 2x3x4 --shape 4
        /// ('scalar' for a 0-dimensional one); default: the op's own.
        #[arg(long = "shape", value_parser = parse_shape)]
        shapes: Vec<Vec<usize>>,
        /// 1: the gradient. 2: the gradient's own gradient (gradgradcheck:
        /// the gradient of ⟨v, op⟩ for a random v, its inputs the op's and
        /// v, named grad_output), after checking that the op's
        /// graph-building rule gives the gradient its tensor rule gives.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
        order: u8,
    },
}

#[derive(Args, Debug)]
struct Common {
    /// full: every element perturbed, every Jacobian entry compared;
    /// fast: random projections vᵀJu per input. Default: fast for the
    /// model, full for an op.
    #[arg(long, value_enum, global = true)]
    mode: Option<Mode>,
    /// f64: the gradchecks. f32: how far the float32 analytic gradients of
    /// the same checks lie from the float64 ones (reported, not judged).
    #[arg(long, value_enum, default_value = "f64", global = true)]
    precision: Precision,
    /// Seed of the network's initialisation, the pair and the projections.
    #[arg(long, default_value_t = 0, global = true)]
    seed: u64,
    /// Also write the results as JSON to this file.
    #[arg(long, value_name = "FILE", global = true)]
    json: Option<PathBuf>,
    /// Central-difference step.
    #[arg(long, default_value_t = 1e-6, global = true)]
    eps: f64,
    /// strict: scale-free, pass when |analytic − numeric| ≤
    /// rtol·max(‖g‖, |numeric|) + 256·ε·F/eps (‖g‖ the norm of the gradient
    /// a comparison projects, ε·F/eps the rounding of a central
    /// difference), rtol 1e-6, so that a term's weight, its mean over
    /// pixels and the size do not decide the verdict. pytorch: PyTorch's
    /// |analytic − numeric| ≤ atol + rtol·|numeric|, atol 1e-5, rtol 1e-3.
    #[arg(long, value_enum, default_value = "strict", global = true)]
    rule: Rule,
    /// The rule's relative tolerance (default 1e-6 strict, 1e-3 pytorch).
    #[arg(long, global = true)]
    rtol: Option<f64>,
    /// The pytorch rule's absolute tolerance (default 1e-5).
    #[arg(long, global = true)]
    atol: Option<f64>,
    /// Random projections per input in fast mode.
    #[arg(long, default_value_t = 3, global = true)]
    projections: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Mode {
    Full,
    Fast,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Rule {
    Strict,
    Pytorch,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Precision {
    F64,
    F32,
}

/// A usage error (exit status 2) rather than a failed check.
#[derive(Debug)]
struct Usage(String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

fn usage(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(Usage(msg.into()))
}

fn parse_shape(s: &str) -> Result<Vec<usize>, String> {
    if s == "scalar" {
        return Ok(Vec::new());
    }
    s.split(['x', 'X'])
        .map(|d| {
            d.trim().parse::<usize>().map_err(|_| {
                format!("'{s}' is not a shape (sizes joined by x, e.g. 2x3x4, or 'scalar')")
            })
        })
        .collect()
}

/// `*` matches any text, `?` one character.
fn glob_match(pattern: &str, name: &str) -> bool {
    fn go(p: &[char], n: &[char]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some(('*', rest)) => (0..=n.len()).any(|k| go(rest, &n[k..])),
            Some(('?', rest)) => !n.is_empty() && go(rest, &n[1..]),
            Some((c, rest)) => n.first() == Some(c) && go(rest, &n[1..]),
        }
    }
    let p: Vec<char> = pattern.chars().collect();
    let n: Vec<char> = name.chars().collect();
    go(&p, &n)
}

/// The names matched by the comma-separated `globs`, in `names`' order;
/// a glob that matches nothing is a usage error naming `flag`.
fn select<'a>(flag: &str, globs: &str, names: &[&'a str]) -> Result<Vec<&'a str>> {
    let globs: Vec<&str> = globs
        .split(',')
        .map(str::trim)
        .filter(|g| !g.is_empty())
        .collect();
    for g in &globs {
        if !names.iter().any(|n| glob_match(g, n)) {
            let shown: Vec<&str> = names.iter().take(12).copied().collect();
            return Err(usage(format!(
                "{flag} '{g}': matches none of the {} names ({}{})",
                names.len(),
                shown.join(", "),
                if names.len() > shown.len() {
                    ", …"
                } else {
                    ""
                }
            )));
        }
    }
    Ok(names
        .iter()
        .copied()
        .filter(|n| globs.iter().any(|g| glob_match(g, n)))
        .collect())
}

fn options(common: &Common, default: Mode) -> Result<GradcheckOptions> {
    if common.rule == Rule::Strict && common.atol.is_some() {
        return Err(usage(
            "--atol: the strict rule has no absolute tolerance (its floor is the rounding of central differences); --rule pytorch has one",
        ));
    }
    let mut tolerance = match common.rule {
        Rule::Strict => Tolerance::STRICT,
        Rule::Pytorch => Tolerance::PYTORCH,
    };
    match &mut tolerance {
        Tolerance::ScaleFree { rtol, .. } => *rtol = common.rtol.unwrap_or(*rtol),
        Tolerance::Pytorch { atol, rtol } => {
            *atol = common.atol.unwrap_or(*atol);
            *rtol = common.rtol.unwrap_or(*rtol);
        }
    }
    Ok(GradcheckOptions {
        eps: common.eps,
        tolerance,
        fast: common.mode.unwrap_or(default) == Mode::Fast,
        projections: common.projections,
        seed: common.seed,
    })
}

/// The network in float32 (as built or loaded), the run's loss, and what
/// the header says of them.
fn network(cli: &Cli) -> Result<(DispSegNet, Loss, String)> {
    let Some(path) = &cli.checkpoint else {
        let model = DispSegNet::preset(cli.preset, cli.common.seed);
        return Ok((
            model,
            Loss::paper(),
            format!("{} preset, seed {}", cli.preset, cli.common.seed),
        ));
    };
    let model = dispsegnet::weights::load_model(path, None)
        .map_err(|e| usage(format!("--checkpoint: {e:#}")))?;
    let saved = read_saved_run(path).map_err(|e| usage(format!("--checkpoint: {e:#}")))?;
    let (loss, extra) = match saved {
        Some(run) => (run.config.loss()?, run.extra_terms),
        None => (Loss::paper(), LossWeights::empty()),
    };
    let mut about = format!("checkpoint {}", path.display());
    let extra: Vec<String> = extra.iter().map(|(n, w)| format!("{n}={w}")).collect();
    if !extra.is_empty() {
        about += &format!(
            " (its run also trained on {}, terms of its own code that this program cannot compute: audit them with dispsegnet::audit::audit_terms)",
            extra.join(", ")
        );
    }
    Ok((model, loss, about))
}

/// A random pair at `size`: images uniform in [−1, 1], labels uniform over
/// the 19 classes with a tenth unlabelled (255). Noise, not a scene:
/// generated scenes have flat patches, where the losses sit on their kinks
/// (an L1 of exactly 0, SSIM at its clamp) and central differences
/// disagree with any gradient.
fn batch(size: (usize, usize), seed: u64) -> LossInputs {
    let (h, w) = size;
    let mut rng = Rng::new(seed);
    let mut image = || Tensor::rand_uniform(&[1, 3, h, w], -1.0, 1.0, DType::F64, &mut rng);
    let (left, right) = (image(), image());
    let labels: Vec<f64> = (0..h * w)
        .map(|_| {
            let c = rng.below(21);
            if c >= 19 {
                255.0
            } else {
                c as f64
            }
        })
        .collect();
    LossInputs {
        left,
        right,
        labels: Some(Tensor::from_vec(labels, &[1, h, w])),
    }
}

fn to_dtype(b: &LossInputs, dtype: DType) -> LossInputs {
    LossInputs {
        left: b.left.to_dtype(dtype),
        right: b.right.to_dtype(dtype),
        labels: b.labels.as_ref().map(|l| l.to_dtype(dtype)),
    }
}

fn audit_model(cli: &Cli) -> Result<Table> {
    let (model32, run_loss, about) = network(cli)?;
    let (h, w) = cli.size;
    if let Some(why) = model32.config().training_size_problem(h, w) {
        return Err(usage(format!("--size {h}x{w}: {why}")));
    }
    let term_names: Vec<&str> = run_loss.names().collect();
    let picked = select("--terms", &cli.terms, &term_names)?;
    let loss = if picked.is_empty() {
        run_loss.clone()
    } else {
        run_loss.only(&picked)?
    };
    let checked_terms = if picked.is_empty() {
        Loss::default()
    } else {
        loss.clone()
    };
    let param_names: Vec<String> = model32.named_params().into_iter().map(|(n, _)| n).collect();
    let refs: Vec<&str> = param_names.iter().map(String::as_str).collect();
    let params = select("--params", &cli.params, &refs)?;
    if checked_terms.is_empty() && params.is_empty() {
        return Err(usage("--terms '' and --params '': nothing to check"));
    }

    model32.train();
    let model64 = copy_in(&model32, DType::F64);
    let batch64 = batch(cli.size, cli.common.seed);
    let opts = options(&cli.common, Mode::Fast)?;
    let header = format!(
        "audit of {about}, training mode, a random {h}x{w} pair (seed {}); terms: {}",
        cli.common.seed,
        if checked_terms.is_empty() {
            "none checked".to_string()
        } else {
            picked.join(", ")
        }
    );
    let mut checks: Vec<Check> = Vec::new();
    if !checked_terms.is_empty() {
        checks.extend(audit_terms(&model64, &batch64, &checked_terms, &opts)?);
    }
    if !params.is_empty() {
        checks.push(audit_params(&model64, &batch64, &loss, &params, &opts)?);
    }
    if cli.common.precision == Precision::F64 {
        return Ok(Table::checks(header, &opts, checks));
    }
    // The same checks' analytic gradients in float32 against float64.
    let batch32 = to_dtype(&batch64, DType::F32);
    let reads: Vec<(String, Vec<String>)> = checks
        .iter()
        .filter_map(|c| {
            let term = c.function.strip_prefix("term ")?;
            Some((
                term.to_string(),
                c.report.inputs.iter().map(|i| i.name.clone()).collect(),
            ))
        })
        .collect();
    let mut rows = Vec::new();
    let g64 = term_gradients(&model64, &batch64, &checked_terms, &reads)?;
    let g32 = term_gradients(&model32, &batch32, &checked_terms, &reads)?;
    for ((term, outputs), (a, b)) in reads.iter().zip(g32.iter().zip(&g64)) {
        for (o, (a, b)) in outputs.iter().zip(a.iter().zip(b)) {
            rows.push(Distance::between(format!("term {term}"), o, a, b));
        }
    }
    if !params.is_empty() {
        let a = param_gradients(&model32, &batch32, &loss, &params)?;
        let b = param_gradients(&model64, &batch64, &loss, &params)?;
        for (p, (a, b)) in params.iter().zip(a.iter().zip(&b)) {
            rows.push(Distance::between("total loss".into(), p, a, b));
        }
    }
    Ok(Table::distances(header, rows))
}

/// A copy of `model` (parameters and running statistics) in `dtype`.
fn copy_in(model: &DispSegNet, dtype: DType) -> DispSegNet {
    let copy = DispSegNet::new(model.config().clone(), 0).expect("the model's own configuration");
    for ((_, a), (_, b)) in copy.named_params().iter().zip(model.named_params()) {
        a.set_value(b.value().to_dtype(dtype));
    }
    for ((_, a), (_, b)) in copy.named_buffers().iter().zip(model.named_buffers()) {
        a.set(b.get());
    }
    copy.to_dtype(dtype);
    copy.train();
    copy
}

/// The op's inputs at `shapes` (or its own), checked for the op's
/// function: a shape the op cannot take is a usage error.
fn audit_op(common: &Common, name: &str, shapes: &[Vec<usize>], order: u8) -> Result<Table> {
    let op = ops::find(name).expect("clap accepts only the ops' names");
    if order == 2 && common.precision == Precision::F32 {
        return Err(usage(
            "--precision f32 compares first-order gradients only; leave it out with --order 2",
        ));
    }
    let shapes: Vec<Vec<usize>> = if shapes.is_empty() {
        op.shapes.iter().map(|s| s.to_vec()).collect()
    } else if shapes.len() != op.shapes.len() {
        return Err(usage(format!(
            "op {name} takes {} inputs ({}), --shape was given {} times",
            op.shapes.len(),
            op.inputs
                .iter()
                .zip(op.shapes)
                .map(|(n, s)| format!("{n} like {}", ops::shape_text(s)))
                .collect::<Vec<_>>()
                .join(", "),
            shapes.len()
        )));
    } else {
        shapes.to_vec()
    };
    let mut rng = Rng::new(common.seed);
    let inputs: Vec<Tensor> = shapes
        .iter()
        .zip(op.values)
        .map(|(s, v)| ops::draw(s, *v, &mut rng))
        .collect();
    let names: Vec<String> = (0..inputs.len())
        .map(|i| format!("{} ({})", op.inputs[i], ops::shape_text(&shapes[i])))
        .collect();
    let f = |v: &[Var]| (op.f)(v);
    probe(name, &f, &inputs)?;
    let opts = options(common, Mode::Full)?;
    let header = format!(
        "audit of op {name}{}: {} (seed {})",
        if order == 2 {
            ", second order (gradgradcheck: the gradient of ⟨v, op⟩ for a random v, grad_output)"
        } else {
            ""
        },
        op.what,
        common.seed
    );
    if common.precision == Precision::F64 {
        let named: Vec<(&str, Tensor)> = names.iter().map(String::as_str).zip(inputs).collect();
        let check = if order == 2 {
            audit_second_order(format!("op {name}, second order"), f, &named, &opts)?
        } else {
            audit_function(format!("op {name}"), f, &named, &opts)?
        };
        return Ok(Table::checks(header, &opts, vec![check]));
    }
    let vjp = |inputs: &[Tensor], upstream: &Tensor| -> Vec<Tensor> {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::param(t.clone())).collect();
        let y = f(&vars);
        let refs: Vec<&Var> = vars.iter().collect();
        grad(&y, &upstream.to_dtype(y.value().dtype()), &refs)
            .into_iter()
            .zip(inputs)
            .map(|(g, t)| g.unwrap_or_else(|| t.zeros_like()))
            .collect()
    };
    let out_shape = f(&inputs
        .iter()
        .map(|t| Var::constant(t.clone()))
        .collect::<Vec<_>>())
    .shape();
    let upstream = Tensor::randn(&out_shape, 0.0, 1.0, DType::F64, &mut rng);
    let inputs32: Vec<Tensor> = inputs.iter().map(|t| t.to_dtype(DType::F32)).collect();
    let (a, b) = (vjp(&inputs32, &upstream), vjp(&inputs, &upstream));
    let rows = names
        .iter()
        .zip(a.iter().zip(&b))
        .map(|(n, (a, b))| Distance::between(format!("op {name}"), n, a, b))
        .collect();
    Ok(Table::distances(header, rows))
}

/// Run the op once, so that shapes it cannot take are a usage error with
/// its message rather than a panic in the middle of the check.
fn probe(name: &str, f: &dyn Fn(&[Var]) -> Var, inputs: &[Tensor]) -> Result<()> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let vars: Vec<Var> = inputs.iter().map(|t| Var::param(t.clone())).collect();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(&vars).shape()));
    std::panic::set_hook(hook);
    result.map(|_| ()).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        let shapes: Vec<String> = inputs.iter().map(|t| ops::shape_text(t.shape())).collect();
        usage(format!(
            "op {name} cannot take inputs of shapes {}: {msg}",
            shapes.join(", ")
        ))
    })
}

fn write_json(path: &Path, table: &Table) -> Result<()> {
    let text = serde_json::to_string_pretty(&table.json())?;
    layers::write_atomic(path, text.as_bytes()).map_err(|e| anyhow!("--json: {e}"))
}

fn run(cli: &Cli) -> Result<bool> {
    let table = match &cli.command {
        Some(Command::Op {
            name,
            shapes,
            order,
        }) => audit_op(&cli.common, name, shapes, *order)?,
        None => audit_model(cli)?,
    };
    print!("{table}");
    if let Some(p) = &cli.common.json {
        write_json(p, &table)?;
    }
    Ok(table.passed())
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<Usage>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

//! `autograd`: reverse-mode automatic differentiation over `tensor`, as
//! micrograd does it, on N-dimensional tensors.
//!
//! - [`Var`] is a tensor that may take part in gradient computation: a
//!   leaf ([`Var::param`] collects a gradient, [`Var::constant`] never
//!   does) or the result of an op. Every op on `Var`s records its parents
//!   and a backward closure (its vector-Jacobian product) next to its
//!   forward, a file per family under [`ops`]: element-wise, reductions,
//!   shape, softmax, matmul, convolutions, batch norm, pooling, resizing,
//!   warps, cost volumes, losses. [`Var::from_op`] defines an op of your
//!   own.
//! - [`Var::backward`] walks the graph in reverse topological order,
//!   accumulates each leaf's gradient into [`Var::grad`], and frees each
//!   closure's saved tensors as soon as it has run. [`grad`] returns
//!   gradients without touching `grad` (as `torch.autograd.grad`);
//!   [`no_grad`] runs code without recording.
//! - [`grad_vars`] with `create_graph` returns gradients as recorded
//!   `Var`s, differentiable again (gradient penalties, Hessian-vector
//!   products): each op has a graph-building backward beside its tensor
//!   one, which first-order passes never touch. [`gradgradcheck`] audits
//!   second derivatives as [`gradcheck()`] audits first ones.
//! - [`gradcheck()`] audits any function of `Var`s against float64 central
//!   differences and returns a [`GradcheckReport`], pass or fail.
//! - [`Communicator`]: the collectives of data-parallel training;
//!   [`profile`]: time and memory per op.
//!
//! ```
//! use autograd::Var;
//! use tensor::Tensor;
//!
//! // y = Σ (w·x)², so ∂y/∂w = 2(w·x)·x.
//! let x = Var::constant(Tensor::from_vec(vec![1.0f64, 2.0, 3.0], &[3]));
//! let w = Var::param(Tensor::from_vec(vec![0.5f64, -1.0, 2.0], &[3]));
//! let y = w.mul(&x).square().sum_all();
//! y.backward().unwrap();
//! assert_eq!(y.value().to_vec_f64(), [40.25]);
//! assert_eq!(w.grad().unwrap().to_vec_f64(), [1.0, -8.0, 36.0]);
//! assert!(x.grad().is_none()); // a constant gets no gradient
//! ```

#![warn(missing_docs)]

pub mod comm;
mod grad_graph;
pub mod gradcheck;
pub mod ops;
pub mod profile;
mod var;

pub use comm::{Communicator, Solo};
pub use grad_graph::{grad_vars, GradError};
pub use gradcheck::{
    gradcheck, gradcheck_named, gradgradcheck, gradgradcheck_named, CheckMode, Comparison,
    GradcheckError, GradcheckOptions, GradcheckReport, GradgradcheckError, InputReport, Location,
    Tolerance, Verdict,
};
pub use var::{
    enable_grad, grad, is_grad_enabled, no_grad, BackwardError, BackwardFn, GraphBackwardFn,
    NoGradGuard, OpNodes, Var,
};

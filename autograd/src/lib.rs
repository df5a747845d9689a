//! `autograd`: reverse-mode automatic differentiation over `tensor`.
//!
//! A [`Var`] wraps a tensor; every op on `Var`s records its parents and a
//! backward closure next to its forward (see `ops/`). [`Var::backward`]
//! walks the graph in reverse topological order and frees each closure's
//! saved tensors as soon as it has run. [`gradcheck`] audits any function
//! against float64 central differences.

pub mod comm;
pub mod gradcheck;
pub mod ops;
pub mod profile;
mod var;

pub use comm::{Communicator, Solo};
pub use gradcheck::{gradcheck, GradcheckError, GradcheckOptions};
pub use var::{grad, is_grad_enabled, no_grad, BackwardError, BackwardFn, NoGradGuard, Var};

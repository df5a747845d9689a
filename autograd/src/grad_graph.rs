//! Gradients as `Var`s: the graph-building backward pass behind
//! [`grad_vars`]. Each op's graph-building rule records the ops that
//! compute its inputs' gradients, so the gradients can be differentiated
//! again (a gradient penalty, a Hessian-vector product, `gradgradcheck`).
//! The graph is left in place: a later backward through it, or through the
//! gradients, still finds every op's rules.

use std::collections::{HashMap, HashSet};

use crate::var::{topo_order, NoGradGuard, OpNodes, Parent};
use crate::{grad, Var};

/// Why [`grad_vars`] gave no gradients.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GradError {
    /// The output was computed from nothing that needs a gradient.
    #[error(
        "grad_vars: the output needs no gradient (it was computed only from constants, detached or frozen parameters, or under no_grad)"
    )]
    NeedsNoGradient,
    /// An op on the way to an input has no graph-building backward, so its
    /// gradient could not be differentiated.
    #[error(
        "grad_vars with create_graph: op '{op}' has no graph-building backward, so its gradient cannot be differentiated (an op made with Var::from_op has a tensor backward only: write its backward in Var ops with Var::from_op_differentiable or Var::from_op_with_graph), or use create_graph = false"
    )]
    NoGraphBackward {
        /// The op's name.
        op: &'static str,
    },
    /// A first-order backward already ran through this graph and freed
    /// its rules.
    #[error(
        "grad_vars: this graph was already differentiated by a first-order backward, which frees it; run the forward again (or take the graph-building gradients first)"
    )]
    Freed,
}

/// The gradients of `output`, with upstream gradient `upstream` (of the
/// output's shape), with respect to each of `inputs` (leaves or
/// intermediate values; None where an input gets none), as
/// `torch.autograd.grad`.
///
/// With `create_graph`, every op on the way computes its inputs' gradients
/// with its graph-building rule: the gradients are recorded `Var`s, as
/// differentiable as any (with respect to the inputs, to `upstream`, and
/// to everything else the output depends on), and the graph stays in
/// place for a later backward (PyTorch's `create_graph=True`, which
/// implies `retain_graph`). Only ops on a path to some input run. Without
/// it, the gradients are constants, computed by the first-order pass of
/// [`grad`] (which frees the graph).
///
/// No `grad` field is touched.
///
/// # Errors
/// [`GradError::NeedsNoGradient`] if `output` needs none;
/// [`GradError::NoGraphBackward`] naming the first op met (from the
/// output) without a graph-building rule; [`GradError::Freed`] if a
/// first-order backward already ran through the graph.
///
/// # Example
///
/// The Hessian-vector product of `f(x) = Σ x³` (`∇f = 3x²`, `H = diag(6x)`):
///
/// ```
/// use autograd::{grad_vars, Var};
/// use tensor::Tensor;
///
/// let x = Var::param(Tensor::from_vec(vec![1.0f64, -2.0], &[2]));
/// let f = x.powf(3.0).sum_all();
/// let one = Var::constant(f.value().ones_like());
/// let g = grad_vars(&f, &one, &[&x], true).unwrap().remove(0).unwrap();
/// assert_eq!(g.value().to_vec_f64(), [3.0, 12.0]);
/// let v = Var::constant(Tensor::from_vec(vec![1.0f64, 1.0], &[2]));
/// let hv = grad_vars(&g, &v, &[&x], false).unwrap().remove(0).unwrap();
/// assert_eq!(hv.value().to_vec_f64(), [6.0, -12.0]);
/// ```
pub fn grad_vars(
    output: &Var,
    upstream: &Var,
    inputs: &[&Var],
    create_graph: bool,
) -> Result<Vec<Option<Var>>, GradError> {
    assert_eq!(
        output.shape(),
        upstream.shape(),
        "grad_vars: upstream gradient of shape {:?} for an output of shape {:?}",
        upstream.shape(),
        output.shape()
    );
    if !output.requires_grad() {
        return Err(GradError::NeedsNoGradient);
    }
    if !create_graph {
        let first = grad(output, &upstream.value(), inputs);
        return Ok(first.into_iter().map(|g| g.map(Var::constant)).collect());
    }
    // The gradients' ops are recorded whatever the caller's setting (as
    // PyTorch's engine runs with grad mode = create_graph).
    let _recording = NoGradGuard::set(true);
    let ids: Vec<u64> = inputs.iter().map(|v| v.id()).collect();
    let (order, _) = topo_order(Parent::of(output));
    let needed = on_paths_to(&order, &ids)?;
    let mut pending: HashMap<u64, Var> = HashMap::new();
    pending.insert(output.id(), upstream.clone());
    let mut found: HashMap<u64, Var> = HashMap::new();
    for handle in order.iter().rev() {
        let node = handle.node().expect("walked nodes need a gradient");
        if !needed.contains(&node.id) {
            continue;
        }
        let Some(g) = pending.remove(&node.id) else {
            continue;
        };
        if ids.contains(&node.id) {
            found.insert(node.id, g.clone());
        }
        let (name, parents, rule) = {
            let grad_fn = node.grad_fn.lock().expect("grad_fn lock poisoned");
            match grad_fn.as_ref() {
                Some(f) => (f.name, f.parents.clone(), f.graph.clone()),
                None => continue,
            }
        };
        let rule = rule.ok_or(GradError::NoGraphBackward { op: name })?;
        let nodes = OpNodes {
            name,
            parents: &parents,
            output: node,
        };
        let parent_grads = rule(&g, &nodes);
        assert_eq!(
            parent_grads.len(),
            parents.len(),
            "{name}: graph-building backward returned {} gradients for {} inputs",
            parent_grads.len(),
            parents.len()
        );
        for (p, pg) in parents.iter().zip(parent_grads) {
            let (Some(pn), Some(pg)) = (p.node(), pg) else {
                continue;
            };
            assert_eq!(
                pg.shape(),
                &pn.shape[..],
                "{name}: graph-building backward gave a gradient of shape {:?} for an input of shape {:?}",
                pg.shape(),
                pn.shape
            );
            let acc = match pending.remove(&pn.id) {
                Some(old) => old.add(&pg),
                None => pg,
            };
            pending.insert(pn.id, acc);
        }
    }
    Ok(ids.iter().map(|id| found.remove(id)).collect())
}

/// The nodes of `order` (parents before their users) from which some node
/// of `wanted` can be reached: the only ones whose rules a pass for
/// `wanted` needs. [`GradError::Freed`] if an op among them has lost its
/// rules to a first-order backward.
fn on_paths_to(order: &[Parent], wanted: &[u64]) -> Result<HashSet<u64>, GradError> {
    let mut needed = HashSet::new();
    for handle in order {
        let node = handle.node().expect("walked nodes need a gradient");
        let grad_fn = node.grad_fn.lock().expect("grad_fn lock poisoned");
        let reaches = match grad_fn.as_ref() {
            None if node.is_op => return Err(GradError::Freed),
            None => wanted.contains(&node.id),
            Some(f) => {
                wanted.contains(&node.id)
                    || f.parents
                        .iter()
                        .any(|p| p.node().is_some_and(|pn| needed.contains(&pn.id)))
            }
        };
        if reaches {
            needed.insert(node.id);
        }
    }
    Ok(needed)
}

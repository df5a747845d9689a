//! `Var`: a tensor that may take part in gradient computation. Each value
//! produced by an op remembers its parents and a backward closure (its
//! vector-Jacobian product); `backward` walks them in reverse topological
//! order, as micrograd does.
//!
//! The graph links graph nodes, not values: an op's result is kept alive
//! by the `Var` handles the program holds and by the backward closures
//! that saved it, not by the ops that consumed it. So, as in PyTorch, a
//! value no backward needs is freed as soon as the program drops it, and a
//! saved one as soon as the last closure that saved it has run.

use std::cell::Cell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};

use tensor::Tensor;

use crate::profile::{self, Phase};

/// A backward closure: given the gradient of the op's output, the gradient
/// of each parent (None where a parent gets none). Called at most once, so
/// the tensors it saved are freed as soon as it has run.
pub type BackwardFn = Box<dyn FnOnce(&Tensor) -> Vec<Option<Tensor>> + Send + Sync>;

/// A graph-building backward: given the gradient of the op's output as a
/// [`Var`], the gradient of each parent as a `Var` built from recorded
/// ops, so that it can itself be differentiated (see [`grad_vars`]).
/// [`OpNodes`] turns the tensors the op saved back into `Var`s attached to
/// the op's inputs and output. It may run any number of times (each
/// graph-building pass leaves the graph in place).
///
/// [`grad_vars`]: crate::grad_vars
pub type GraphBackwardFn = Arc<dyn Fn(&Var, &OpNodes) -> Vec<Option<Var>> + Send + Sync>;

pub(crate) struct GradFn {
    pub(crate) name: &'static str,
    pub(crate) parents: Vec<Parent>,
    /// The first-order rule on tensors; None for an op defined by its
    /// graph-building rule alone ([`Var::from_op_differentiable`]).
    backward: Option<BackwardFn>,
    /// The graph-building rule, if the op has one.
    pub(crate) graph: Option<GraphBackwardFn>,
}

/// What an op keeps of one of its inputs.
#[derive(Clone)]
pub(crate) enum Parent {
    /// Needs no gradient: nothing.
    Constant,
    /// A leaf that collects a gradient: the whole handle (its value is
    /// owned by a module or the caller anyway; the leaf hook is given it).
    Leaf(Var),
    /// Another op's result: its graph node only, not its value.
    Op(Arc<Node>),
}

impl Parent {
    pub(crate) fn of(v: &Var) -> Parent {
        match (v.requires_grad(), v.node.is_op) {
            (false, _) => Parent::Constant,
            (true, false) => Parent::Leaf(v.clone()),
            (true, true) => Parent::Op(v.node.clone()),
        }
    }

    pub(crate) fn node(&self) -> Option<&Arc<Node>> {
        match self {
            Parent::Constant => None,
            Parent::Leaf(v) => Some(&v.node),
            Parent::Op(n) => Some(n),
        }
    }
}

pub(crate) struct Node {
    pub(crate) id: u64,
    /// Fixed for an op's result; a leaf's may be switched (freezing).
    requires_grad: AtomicBool,
    /// Produced by a recorded op (its closure may since have run).
    pub(crate) is_op: bool,
    /// The value's shape, to check the gradients backward gives it.
    pub(crate) shape: Box<[usize]>,
    grad: Mutex<Option<Tensor>>,
    pub(crate) grad_fn: Mutex<Option<GradFn>>,
}

/// The graph nodes of an op's inputs and output, handed to its
/// graph-building backward ([`GraphBackwardFn`]): they turn a tensor the
/// op saved at forward time back into a `Var` attached to the graph, so
/// that what the backward computes from it is differentiable with respect
/// to that input (or, through the output, to everything the output
/// depends on).
pub struct OpNodes<'a> {
    pub(crate) name: &'static str,
    pub(crate) parents: &'a [Parent],
    pub(crate) output: &'a Arc<Node>,
}

impl OpNodes<'_> {
    /// Input `i` of the op (in the order of its parents), with `value`, the
    /// value it had at forward time. An input that needs no gradient comes
    /// back as a constant.
    ///
    /// # Panics
    /// If there is no input `i`, or `value` is not of the input's shape.
    pub fn input(&self, i: usize, value: &Tensor) -> Var {
        let parent = self.parents.get(i).unwrap_or_else(|| {
            panic!(
                "{}: input {i} asked of an op of {} inputs",
                self.name,
                self.parents.len()
            )
        });
        match parent.node() {
            None => Var::constant(value.clone()),
            Some(node) => self.bind(node, value, &format!("input {i}")),
        }
    }

    /// The op's own output, with `value` (the forward's result, as the op
    /// saved it).
    ///
    /// # Panics
    /// If `value` is not of the output's shape.
    pub fn output(&self, value: &Tensor) -> Var {
        self.bind(self.output, value, "the output")
    }

    fn bind(&self, node: &Arc<Node>, value: &Tensor, what: &str) -> Var {
        assert_eq!(
            value.shape(),
            &node.shape[..],
            "{}: a value of shape {:?} given for {what}, of shape {:?}",
            self.name,
            value.shape(),
            node.shape
        );
        Var {
            node: node.clone(),
            value: Arc::new(RwLock::new(value.clone())),
        }
    }
}

/// A node of the computation graph with its value. Clones share both.
#[derive(Clone)]
pub struct Var {
    node: Arc<Node>,
    value: Arc<RwLock<Tensor>>,
}

static NEXT_ID: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static GRAD_ENABLED: Cell<bool> = const { Cell::new(true) };
}

/// Is the graph being recorded on this thread?
pub fn is_grad_enabled() -> bool {
    GRAD_ENABLED.with(|g| g.get())
}

/// Run `f` without recording any op (as `torch.no_grad()`).
pub fn no_grad<R>(f: impl FnOnce() -> R) -> R {
    let _guard = NoGradGuard::new();
    f()
}

/// Run `f` recording ops, even inside [`no_grad`] (as
/// `torch.enable_grad()`).
pub fn enable_grad<R>(f: impl FnOnce() -> R) -> R {
    let _guard = NoGradGuard::set(true);
    f()
}

/// Disables recording on this thread until dropped.
pub struct NoGradGuard {
    previous: bool,
}

impl NoGradGuard {
    /// Stop recording until the guard is dropped (then the previous
    /// setting comes back).
    pub fn new() -> NoGradGuard {
        NoGradGuard::set(false)
    }

    /// Record (`on`) or not until the guard is dropped.
    pub(crate) fn set(on: bool) -> NoGradGuard {
        NoGradGuard {
            previous: GRAD_ENABLED.with(|g| g.replace(on)),
        }
    }
}

impl Default for NoGradGuard {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for NoGradGuard {
    fn drop(&mut self) {
        GRAD_ENABLED.with(|g| g.set(self.previous));
    }
}

impl Var {
    fn new_node(value: Tensor, requires_grad: bool, grad_fn: Option<GradFn>) -> Var {
        Var {
            node: Arc::new(Node {
                id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
                requires_grad: AtomicBool::new(requires_grad),
                is_op: grad_fn.is_some(),
                shape: value.shape().into(),
                grad: Mutex::new(None),
                grad_fn: Mutex::new(grad_fn),
            }),
            value: Arc::new(RwLock::new(value)),
        }
    }

    /// A leaf: an input or a parameter.
    pub fn leaf(value: Tensor, requires_grad: bool) -> Var {
        Var::new_node(value, requires_grad, None)
    }

    /// A leaf that collects gradients.
    pub fn param(value: Tensor) -> Var {
        Var::leaf(value, true)
    }

    /// A leaf that never gets a gradient.
    pub fn constant(value: Tensor) -> Var {
        Var::leaf(value, false)
    }

    /// The result of an op: the way to define a differentiable op of your
    /// own, with its own backward (the role of `torch.autograd.Function`
    /// or `jax.custom_vjp`), for a first-order backward on tensors (the
    /// ops of this crate add a graph-building one beside it with
    /// [`Var::from_op_with_graph`]).
    ///
    /// You compute the forward `value` from the parents' values (on
    /// tensors, under no recording), and give `backward`, the op's
    /// vector-Jacobian product: called with the gradient `g` of the
    /// output (of `value`'s shape), it returns one entry
    /// per parent, in the order of `parents`: `Some(gᵀ·∂value/∂parent)`
    /// or `None` where that parent gets no gradient. `name` names the op
    /// in profiles, in [`Var::op_name`] and in the panics below.
    ///
    /// The op is recorded only when recording is on (not under
    /// [`no_grad`]) and some parent needs a gradient; otherwise the result
    /// is a constant and `backward` (with what it saved) is dropped at
    /// once.
    ///
    /// # Example
    ///
    /// softplus(x) = ln(1 + eˣ), whose derivative is the logistic
    /// σ(x) = eˣ / (1 + eˣ), checked against central differences:
    ///
    /// ```
    /// use autograd::{gradcheck_named, GradcheckOptions, Var};
    /// use tensor::{DType, Rng, Tensor};
    ///
    /// fn softplus(x: &Var) -> Var {
    ///     let e = x.value().exp();
    ///     let y = e.add_scalar(1.0).log();
    ///     // What backward needs, moved into it: σ(x) (a tensor handle).
    ///     let sigma = e.div(&e.add_scalar(1.0));
    ///     Var::from_op("softplus", y, &[x], move |g| vec![Some(g.mul(&sigma))])
    /// }
    ///
    /// let x = Tensor::randn(&[3, 4], 0.0, 2.0, DType::F64, &mut Rng::new(0));
    /// let report = gradcheck_named(
    ///     |v| softplus(&v[0]),
    ///     &[("x", x)],
    ///     &GradcheckOptions::default(),
    /// )
    /// .unwrap_or_else(|e| panic!("{e}"));
    /// assert!(report.passed());
    /// assert!(report.inputs[0].max_abs_error < 1e-8, "{report}");
    ///
    /// // It composes with the built-in ops like any other.
    /// let p = Var::param(Tensor::from_vec(vec![0.0f64, 2.0], &[2]));
    /// softplus(&p).sum_all().backward().unwrap();
    /// let g = p.grad().unwrap().to_vec_f64();
    /// assert!((g[0] - 0.5).abs() < 1e-12 && (g[1] - 0.880797077977882).abs() < 1e-12);
    /// ```
    ///
    /// # Limits
    ///
    /// - `backward` runs once at most, on the thread that calls
    ///   `backward`/[`grad`]; it must own what it reads (`move`; tensors
    ///   are cheap shared handles), which stays alive until it has run or
    ///   the graph is dropped. A second backward through the same graph
    ///   panics: run the forward again.
    /// - It works on tensors, and what it computes is not recorded: an op
    ///   made with `from_op` has no second derivative. A graph-building
    ///   [`grad_vars`](crate::grad_vars) through it fails with
    ///   [`GradError::NoGraphBackward`](crate::GradError::NoGraphBackward)
    ///   naming the op. For gradients of gradients write the backward in
    ///   `Var` ops: [`Var::from_op_differentiable`] (one rule for every
    ///   order) or [`Var::from_op_with_graph`] (a tensor rule for the first
    ///   order beside it).
    /// - The gradient is that of `value` as a function of the parents'
    ///   values only; anything else the forward reads (captured tensors,
    ///   scalars) is a constant. Nothing checks that `backward` is the
    ///   derivative of the forward: [`gradcheck`](crate::gradcheck()) it in
    ///   float64.
    /// - A gradient returned for a parent that needs none is dropped (test
    ///   [`Var::requires_grad`] at forward time to skip computing it).
    ///
    /// # Panics
    /// During backward, naming the op: if `backward` returns other than one
    /// entry per parent, or a gradient whose shape is not its parent's.
    /// Dtype and device are not checked: give each gradient its parent's
    /// (another panics where it is added to the parent's other gradients,
    /// or reaches a leaf's `grad` as it is).
    pub fn from_op(
        name: &'static str,
        value: Tensor,
        parents: &[&Var],
        backward: impl FnOnce(&Tensor) -> Vec<Option<Tensor>> + Send + Sync + 'static,
    ) -> Var {
        if !Var::records(name, &value, parents) {
            return Var::constant(value);
        }
        Var::record(name, value, parents, Some(Box::new(backward)), None)
    }

    /// As [`Var::from_op`], with a second, graph-building backward beside
    /// the tensor one: `backward` serves first-order passes (`backward`,
    /// [`grad`]) as in `from_op`, `graph_backward` the graph-building ones
    /// ([`grad_vars`](crate::grad_vars) with `create_graph`), whose result
    /// can be differentiated again. Both must compute the same gradient;
    /// [`gradgradcheck`](crate::gradgradcheck()) checks that they do, and
    /// that `graph_backward`'s own derivative is right. Every op of this
    /// crate is written with it.
    ///
    /// `graph_backward` is called with the output's gradient as a `Var`
    /// and the op's [`OpNodes`], which attach the tensors it saved to the
    /// op's inputs and output. It should save only what `backward` saves
    /// (the same tensor handles), so that a first-order pass keeps its
    /// memory.
    pub fn from_op_with_graph(
        name: &'static str,
        value: Tensor,
        parents: &[&Var],
        backward: impl FnOnce(&Tensor) -> Vec<Option<Tensor>> + Send + Sync + 'static,
        graph_backward: impl Fn(&Var, &OpNodes) -> Vec<Option<Var>> + Send + Sync + 'static,
    ) -> Var {
        if !Var::records(name, &value, parents) {
            return Var::constant(value);
        }
        Var::record(
            name,
            value,
            parents,
            Some(Box::new(backward)),
            Some(Arc::new(graph_backward)),
        )
    }

    /// An op of your own whose backward is written in `Var` ops: it gets
    /// derivatives of every order for free. `backward` receives the
    /// output's gradient `g` as a `Var` and the op's [`OpNodes`], through
    /// which it turns the tensors it saved back into `Var`s
    /// (`nodes.input(i, &x)` for input `i`, `nodes.output(&y)` for the
    /// output), and returns one entry per parent, as [`Var::from_op`]'s
    /// backward does. A first-order pass runs it without recording.
    ///
    /// # Example
    ///
    /// softplus again, its derivative σ(x) = 1 − e^(−softplus(x)) written
    /// from the saved output; its second derivative comes with it:
    ///
    /// ```
    /// use autograd::{gradgradcheck, grad_vars, GradcheckOptions, Var};
    /// use tensor::{DType, Rng, Tensor};
    ///
    /// fn softplus(x: &Var) -> Var {
    ///     let y = x.value().exp().add_scalar(1.0).log();
    ///     let saved = y.clone();
    ///     Var::from_op_differentiable("softplus", y, &[x], move |g, nodes| {
    ///         let sigma = nodes.output(&saved).neg().exp().neg().add_scalar(1.0);
    ///         vec![Some(g.mul(&sigma))]
    ///     })
    /// }
    ///
    /// let x = Tensor::randn(&[3, 4], 0.0, 2.0, DType::F64, &mut Rng::new(0));
    /// let report = gradgradcheck(|v| softplus(&v[0]), &[x], &GradcheckOptions::default())
    ///     .unwrap_or_else(|e| panic!("{e}"));
    /// assert!(report.passed());
    ///
    /// // d²/dx² softplus = σ(x)(1 − σ(x)): 1/4 at 0.
    /// let p = Var::param(Tensor::from_vec(vec![0.0f64], &[1]));
    /// let y = softplus(&p).sum_all();
    /// let dy = grad_vars(&y, &Var::constant(y.value().ones_like()), &[&p], true).unwrap();
    /// let dy = dy[0].as_ref().unwrap();
    /// assert!((dy.value().to_vec_f64()[0] - 0.5).abs() < 1e-12);
    /// dy.sum_all().backward().unwrap();
    /// assert!((p.grad().unwrap().to_vec_f64()[0] - 0.25).abs() < 1e-12);
    /// ```
    pub fn from_op_differentiable(
        name: &'static str,
        value: Tensor,
        parents: &[&Var],
        backward: impl Fn(&Var, &OpNodes) -> Vec<Option<Var>> + Send + Sync + 'static,
    ) -> Var {
        if !Var::records(name, &value, parents) {
            return Var::constant(value);
        }
        Var::record(name, value, parents, None, Some(Arc::new(backward)))
    }

    /// Marks the op's forward in a profile; is it to be recorded (is
    /// recording on, and does some parent need a gradient)?
    fn records(name: &'static str, value: &Tensor, parents: &[&Var]) -> bool {
        if profile::active() {
            profile::mark(Phase::Forward, name, value.device());
        }
        is_grad_enabled() && parents.iter().any(|p| p.requires_grad())
    }

    /// The recorded op (once [`Var::records`] said it is one).
    fn record(
        name: &'static str,
        value: Tensor,
        parents: &[&Var],
        backward: Option<BackwardFn>,
        graph: Option<GraphBackwardFn>,
    ) -> Var {
        let grad_fn = GradFn {
            name,
            parents: parents.iter().copied().map(Parent::of).collect(),
            backward,
            graph,
        };
        Var::new_node(value, true, Some(grad_fn))
    }

    /// Would an op on this value be recorded? (Saves work in op code.)
    pub fn requires_grad(&self) -> bool {
        self.node.requires_grad.load(Ordering::Relaxed)
    }

    /// Switch whether this leaf collects gradients, as PyTorch's
    /// `requires_grad_`: ops recorded from now on see the new setting, so a
    /// frozen parameter gets no gradient and an op none of whose inputs
    /// needs one is not recorded at all (no backward work). Graphs already
    /// recorded are unchanged.
    ///
    /// # Panics
    /// If this is an op's result: its gradient follows from its inputs
    /// (`detach` gives a leaf).
    pub fn set_requires_grad(&self, on: bool) {
        assert!(
            !self.node.is_op,
            "set_requires_grad: only a leaf (an input or a parameter) can be switched; this is the result of an op (detach it first)"
        );
        self.node.requires_grad.store(on, Ordering::Relaxed);
    }

    /// The current value (a cheap clone of the tensor handle).
    pub fn value(&self) -> Tensor {
        self.value.read().expect("value lock poisoned").clone()
    }

    /// Replace a leaf's value (an optimiser step). The shape must not change.
    pub fn set_value(&self, value: Tensor) {
        let mut v = self.value.write().expect("value lock poisoned");
        assert_eq!(
            v.shape(),
            value.shape(),
            "set_value: shape {:?} replaced by {:?}",
            v.shape(),
            value.shape()
        );
        *v = value;
    }

    /// The shape of the value.
    pub fn shape(&self) -> Vec<usize> {
        self.value().shape().to_vec()
    }

    /// The accumulated gradient of a leaf.
    pub fn grad(&self) -> Option<Tensor> {
        self.node.grad.lock().expect("grad lock poisoned").clone()
    }

    /// Replace the accumulated gradient (None clears it).
    pub fn set_grad(&self, grad: Option<Tensor>) {
        *self.node.grad.lock().expect("grad lock poisoned") = grad;
    }

    /// Clear the accumulated gradient (the next backward starts from
    /// none, as PyTorch's `zero_grad(set_to_none=True)`).
    pub fn zero_grad(&self) {
        self.set_grad(None);
    }

    /// The same value, cut from the graph.
    pub fn detach(&self) -> Var {
        Var::constant(self.value())
    }

    /// Stable identity of the node (shared by clones).
    pub fn id(&self) -> u64 {
        self.node.id
    }

    /// The name of the op that produced this value, if it was recorded.
    pub fn op_name(&self) -> Option<&'static str> {
        self.node
            .grad_fn
            .lock()
            .expect("grad_fn lock poisoned")
            .as_ref()
            .map(|g| g.name)
    }

    /// Back-propagate from a one-element value, accumulating into the
    /// `grad` of every leaf that requires one. A value that needs no
    /// gradient (computed from constants, detached or frozen parameters
    /// only, or under `no_grad`) is an error, as in PyTorch: nothing would
    /// receive a gradient.
    pub fn backward(&self) -> Result<(), BackwardError> {
        let v = self.value();
        assert_eq!(
            v.numel(),
            1,
            "backward: called on a value of shape {:?}; give an upstream gradient with backward_with",
            v.shape()
        );
        self.backward_with(&v.ones_like())
    }

    /// Back-propagate an upstream gradient of this value's shape.
    pub fn backward_with(&self, upstream: &Tensor) -> Result<(), BackwardError> {
        self.backward_with_hook(upstream, &mut |_| {})
    }

    /// As `backward_with`, calling `ready(leaf)` as soon as a leaf's
    /// gradient is final (accumulated into its `grad`), while the rest of
    /// the graph is still being differentiated: data-parallel training
    /// starts averaging gradients there. Leaves that get no gradient are
    /// not called.
    pub fn backward_with_hook(
        &self,
        upstream: &Tensor,
        ready: &mut dyn FnMut(&Var),
    ) -> Result<(), BackwardError> {
        if !self.requires_grad() {
            return Err(BackwardError::NeedsNoGradient);
        }
        run_backward(self, upstream, &[], &mut |leaf, g| {
            {
                let mut slot = leaf.node.grad.lock().expect("grad lock poisoned");
                *slot = Some(match slot.take() {
                    Some(old) => old.add(&g),
                    None => g,
                });
            }
            ready(leaf);
        });
        Ok(())
    }
}

/// Why a backward pass did not run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BackwardError {
    #[error(
        "backward: the value needs no gradient (it was computed only from constants, detached or frozen parameters, or under no_grad), so no parameter would get one"
    )]
    /// The value was computed from nothing that needs a gradient.
    NeedsNoGradient,
}

/// The gradients of `output` (with upstream gradient `upstream`) with
/// respect to each of `inputs` (leaves or intermediate values), without
/// touching any `grad` field — as `torch.autograd.grad`.
pub fn grad(output: &Var, upstream: &Tensor, inputs: &[&Var]) -> Vec<Option<Tensor>> {
    let ids: Vec<u64> = inputs.iter().map(|v| v.id()).collect();
    let mut wanted = run_backward(output, upstream, &ids, &mut |_, _| {});
    ids.iter().map(|id| wanted.remove(id)).collect()
}

/// The nodes under `root` (the root first as a parent handle) in DFS
/// post-order, and how many times each leaf is an input of a recorded op
/// among them.
pub(crate) fn topo_order(root: Parent) -> (Vec<Parent>, HashMap<u64, usize>) {
    // Iterative DFS post-order over nodes that have a recorded op.
    let mut order = Vec::new();
    let mut uses = HashMap::new();
    let mut visited = std::collections::HashSet::new();
    let mut stack: Vec<(Parent, bool)> = vec![(root, false)];
    while let Some((p, expanded)) = stack.pop() {
        let node = p
            .node()
            .expect("only parents that need a gradient are walked")
            .clone();
        if expanded {
            order.push(p);
            continue;
        }
        if !visited.insert(node.id) {
            continue;
        }
        stack.push((p, true));
        let grad_fn = node.grad_fn.lock().expect("grad_fn lock poisoned");
        if let Some(g) = grad_fn.as_ref() {
            for parent in &g.parents {
                let Some(pn) = parent.node() else { continue };
                if !pn.is_op {
                    *uses.entry(pn.id).or_insert(0) += 1;
                }
                if !visited.contains(&pn.id) {
                    stack.push((parent.clone(), false));
                }
            }
        }
    }
    (order, uses)
}

/// Differentiate the graph of `root`; each leaf's gradient goes to
/// `on_leaf` the moment it is complete (every op that uses the leaf has
/// run its backward, or, where some of them get no gradient, when the
/// walk reaches the leaf) — only when no `wanted_ids` are asked for, whose
/// gradients are returned instead.
fn run_backward(
    root: &Var,
    upstream: &Tensor,
    wanted_ids: &[u64],
    on_leaf: &mut dyn FnMut(&Var, Tensor),
) -> HashMap<u64, Tensor> {
    let rv = root.value();
    assert_eq!(
        rv.shape(),
        upstream.shape(),
        "backward: upstream gradient of shape {:?} for a value of shape {:?}",
        upstream.shape(),
        rv.shape()
    );
    let mut wanted = HashMap::new();
    if !root.requires_grad() {
        return wanted;
    }
    let (order, mut uses) = topo_order(Parent::of(root));
    let profiling = profile::active();
    if profiling {
        profile::reset_clock(upstream.device());
    }
    let mut pending: HashMap<u64, Tensor> = HashMap::new();
    pending.insert(root.id(), upstream.clone());
    for handle in order.iter().rev() {
        let node = handle.node().expect("walked nodes need a gradient");
        let Some(g) = pending.remove(&node.id) else {
            continue;
        };
        if wanted_ids.contains(&node.id) {
            wanted.insert(node.id, g.clone());
        }
        let grad_fn = node.grad_fn.lock().expect("grad_fn lock poisoned").take();
        let Some(grad_fn) = grad_fn else {
            assert!(
                !node.is_op,
                "backward: this graph was already differentiated once and its saved tensors freed; run the forward again"
            );
            if let (true, Parent::Leaf(leaf)) = (wanted_ids.is_empty(), handle) {
                on_leaf(leaf, g);
            }
            continue;
        };
        let GradFn {
            name,
            parents,
            backward,
            graph,
        } = grad_fn;
        let parent_grads = match backward {
            Some(backward) => {
                // Its saved tensors go with the tensor rule's, not later.
                drop(graph);
                backward(&g)
            }
            None => {
                let graph = graph.expect("an op has a tensor or a graph-building backward");
                let nodes = OpNodes {
                    name,
                    parents: &parents,
                    output: node,
                };
                no_grad(|| graph(&Var::constant(g.clone()), &nodes))
                    .into_iter()
                    .map(|pg| pg.map(|v| v.value()))
                    .collect()
            }
        };
        assert_eq!(
            parent_grads.len(),
            parents.len(),
            "{name}: backward returned {} gradients for {} inputs",
            parent_grads.len(),
            parents.len()
        );
        for (p, pg) in parents.iter().zip(parent_grads) {
            let Some(pn) = p.node() else { continue };
            if let Some(pg) = pg {
                assert_eq!(
                    pg.shape(),
                    &pn.shape[..],
                    "{name}: backward gave a gradient of shape {:?} for an input of shape {:?}",
                    pg.shape(),
                    pn.shape
                );
                let acc = match pending.remove(&pn.id) {
                    Some(old) => old.add(&pg),
                    None => pg,
                };
                pending.insert(pn.id, acc);
            }
            if let (true, Parent::Leaf(leaf)) = (wanted_ids.is_empty(), p) {
                let left = uses.get_mut(&pn.id).expect("every use is counted");
                *left -= 1;
                if *left == 0 {
                    if let Some(g) = pending.remove(&pn.id) {
                        on_leaf(leaf, g);
                    }
                }
            }
        }
        if profiling {
            // The closure's kernels and the accumulation of what it gave.
            profile::mark(Phase::Backward, name, g.device());
        }
    }
    wanted
}

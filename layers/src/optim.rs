//! Adam with PyTorch's semantics, a step schedule, and freezing of
//! parameter sub-trees by name.
//!
//! One step, for each parameter p with gradient g (PyTorch's
//! `_single_tensor_adam`, no weight decay, no amsgrad):
//! t ← t + 1; m ← m + (1 − β₁)(g − m); v ← β₂v + (1 − β₂)g²;
//! p ← p − (lr / (1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε).
//! The moments are kept in the parameter's element type, as PyTorch does.

use std::collections::{BTreeMap, BTreeSet};

use autograd::Var;
use tensor::Tensor;

/// Multiply the learning rate by `factor` every `every` steps (PyTorch's
/// `StepLR`, stepped once per optimiser step).
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct StepLr {
    pub every: u64,
    pub factor: f64,
}

impl StepLr {
    /// The rate of the step that follows `steps_done` steps.
    pub fn lr(&self, base_lr: f64, steps_done: u64) -> f64 {
        assert!(self.every > 0, "StepLr: `every` must be positive");
        base_lr * self.factor.powi((steps_done / self.every) as i32)
    }
}

/// The state of one parameter: its own step count and both moments.
#[derive(Clone, Debug)]
pub struct AdamState {
    pub step: u64,
    pub m: Tensor,
    pub v: Tensor,
}

/// Adam over named parameters.
pub struct Adam {
    params: Vec<(String, Var)>,
    base_lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    schedule: Option<StepLr>,
    frozen: Vec<String>,
    /// The parameters `freeze` stopped collecting gradients (those that
    /// collected them before), to be switched back by `unfreeze`.
    silenced: BTreeSet<String>,
    steps: u64,
    state: BTreeMap<String, AdamState>,
}

/// Does `name` lie in the sub-tree `prefix` (the name itself, or below it)?
pub fn in_subtree(name: &str, prefix: &str) -> bool {
    prefix.is_empty()
        || name == prefix
        || (name.starts_with(prefix) && name.as_bytes().get(prefix.len()) == Some(&b'.'))
}

impl Adam {
    /// β = (0.9, 0.999), ε = 1e-8, as PyTorch's defaults.
    pub fn new(params: Vec<(String, Var)>, lr: f64) -> Adam {
        let mut seen = std::collections::HashSet::new();
        for (n, _) in &params {
            assert!(
                seen.insert(n.clone()),
                "Adam: parameter name '{n}' given twice"
            );
        }
        Adam {
            params,
            base_lr: lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            schedule: None,
            frozen: Vec::new(),
            silenced: BTreeSet::new(),
            steps: 0,
            state: BTreeMap::new(),
        }
    }

    pub fn with_betas(mut self, beta1: f64, beta2: f64) -> Adam {
        self.beta1 = beta1;
        self.beta2 = beta2;
        self
    }

    pub fn with_eps(mut self, eps: f64) -> Adam {
        self.eps = eps;
        self
    }

    /// Apply a step schedule to the base rate.
    pub fn with_schedule(mut self, schedule: StepLr) -> Adam {
        self.schedule = Some(schedule);
        self
    }

    /// The rate the next step uses (the base rate, scheduled).
    pub fn lr(&self) -> f64 {
        match self.schedule {
            Some(s) => s.lr(self.base_lr, self.steps),
            None => self.base_lr,
        }
    }

    /// Set the base rate (the schedule, if any, applies on top of it).
    pub fn set_lr(&mut self, lr: f64) {
        self.base_lr = lr;
    }

    pub fn base_lr(&self) -> f64 {
        self.base_lr
    }

    pub fn schedule(&self) -> Option<StepLr> {
        self.schedule
    }

    /// How many times `step` has run.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn params(&self) -> &[(String, Var)] {
        &self.params
    }

    /// Stop updating every parameter in the sub-tree `prefix`
    /// (`"trunk"` freezes `trunk.*`; `""` freezes everything). The frozen
    /// parameters also stop collecting gradients (`Var::set_requires_grad`),
    /// so backward spends no work on them: none at all on a frozen first
    /// stage, which nothing before it needs a gradient through. That switch
    /// is on the parameters themselves, so every optimiser and graph that
    /// shares them sees it; with data-parallel replicas, freeze the same
    /// sub-trees on every replica (`broadcast_adam` does not carry them).
    pub fn freeze(&mut self, prefix: &str) {
        if !self.frozen.iter().any(|p| p == prefix) {
            self.frozen.push(prefix.to_string());
        }
        for (name, p) in &self.params {
            if in_subtree(name, prefix) && p.requires_grad() {
                p.set_requires_grad(false);
                self.silenced.insert(name.clone());
            }
        }
    }

    /// Undo `freeze` for the sub-tree `prefix`, including any frozen
    /// sub-tree below it; the parameters `freeze` silenced collect gradients
    /// again, but for those still under a frozen sub-tree above `prefix`.
    pub fn unfreeze(&mut self, prefix: &str) {
        self.frozen.retain(|p| !in_subtree(p, prefix));
        for (name, p) in &self.params {
            if in_subtree(name, prefix) && !self.is_frozen(name) && self.silenced.remove(name) {
                p.set_requires_grad(true);
            }
        }
    }

    /// Is this parameter skipped by `step`?
    pub fn is_frozen(&self, name: &str) -> bool {
        self.frozen.iter().any(|p| in_subtree(name, p))
    }

    /// Drop every parameter's gradient.
    pub fn zero_grad(&self) {
        for (_, p) in &self.params {
            p.zero_grad();
        }
    }

    /// One update of every trainable parameter that has a gradient.
    pub fn step(&mut self) {
        let lr = self.lr();
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        for (name, p) in &self.params {
            if !p.requires_grad() || self.is_frozen(name) {
                continue;
            }
            let Some(g) = p.grad() else { continue };
            let value = p.value();
            assert_eq!(
                g.shape(),
                value.shape(),
                "Adam: gradient of shape {:?} for parameter '{name}' of shape {:?}",
                g.shape(),
                value.shape()
            );
            let st = self.state.entry(name.clone()).or_insert_with(|| AdamState {
                step: 0,
                m: value.zeros_like(),
                v: value.zeros_like(),
            });
            st.step += 1;
            let t = st.step;
            let g = g.to_dtype(value.dtype());
            let new_value =
                tensor::adam_update(&value, &g, &mut st.m, &mut st.v, t, lr, b1, b2, eps);
            p.set_value(new_value);
        }
        self.steps += 1;
    }

    /// The per-parameter state (parameters that have been stepped).
    pub fn state(&self) -> &BTreeMap<String, AdamState> {
        &self.state
    }

    /// Restore a saved state: the step count and each parameter's moments.
    /// The caller (the checkpoint loader) has checked names and shapes.
    pub fn restore(&mut self, steps: u64, state: BTreeMap<String, AdamState>) {
        self.steps = steps;
        self.state = state;
    }
}

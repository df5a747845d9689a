//! `Sequential`: children run one after the other, named "0", "1", ….

use autograd::Var;

use crate::module::{join, Buffer, Forward, Module};

#[derive(Default)]
pub struct Sequential {
    children: Vec<Box<dyn Forward>>,
}

impl Sequential {
    pub fn new() -> Sequential {
        Sequential::default()
    }

    /// Append a child (builder style).
    pub fn with(mut self, m: impl Forward + 'static) -> Sequential {
        self.push(m);
        self
    }

    pub fn push(&mut self, m: impl Forward + 'static) {
        self.children.push(Box::new(m));
    }

    pub fn len(&self) -> usize {
        self.children.len()
    }

    pub fn is_empty(&self) -> bool {
        self.children.is_empty()
    }

    /// The `i`-th child.
    pub fn get(&self, i: usize) -> Option<&dyn Forward> {
        self.children.get(i).map(|b| &**b)
    }

    pub fn forward(&self, x: &Var) -> Var {
        self.children.iter().fold(x.clone(), |h, m| m.forward(&h))
    }
}

impl Module for Sequential {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        for (i, m) in self.children.iter().enumerate() {
            m.visit_params(&join(prefix, &i.to_string()), f);
        }
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        for (i, m) in self.children.iter().enumerate() {
            m.visit_buffers(&join(prefix, &i.to_string()), f);
        }
    }
    fn set_training(&self, training: bool) {
        for m in &self.children {
            m.set_training(training);
        }
    }
}

impl Forward for Sequential {
    fn forward(&self, x: &Var) -> Var {
        Sequential::forward(self, x)
    }
}

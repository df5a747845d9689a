//! Leaky ReLU as a module.

use autograd::Var;

use crate::module::{Buffer, Forward, Module};

/// `max(x, 0) + slope · min(x, 0)` (PyTorch's `nn.LeakyReLU`).
#[derive(Copy, Clone, Debug)]
pub struct LeakyReLU {
    pub slope: f64,
}

impl LeakyReLU {
    pub fn new(slope: f64) -> LeakyReLU {
        LeakyReLU { slope }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.leaky_relu(self.slope)
    }
}

impl Module for LeakyReLU {
    fn visit_params(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Var)) {}
    fn visit_buffers(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Buffer)) {}
    fn set_training(&self, _training: bool) {}
}

impl Forward for LeakyReLU {
    fn forward(&self, x: &Var) -> Var {
        LeakyReLU::forward(self, x)
    }
}

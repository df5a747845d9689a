//! The `Module` trait: named parameters and buffers, train/eval mode and
//! moving a whole tree of modules to a device or element type.
//!
//! Names are dotted as PyTorch writes them (`trunk.layer1.0.a.conv.weight`):
//! a composite module visits each child with `join(prefix, "child")`, and
//! leaves report their own tensors with `join(prefix, "weight")`.

use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};

use autograd::Var;
use tensor::{DType, Device, Tensor};

/// `prefix.name`, or `name` at the root.
pub fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

/// A tensor a module keeps but does not train (batch-norm running
/// statistics). Clones share the tensor, like clones of a `Var`.
#[derive(Clone)]
pub struct Buffer(Arc<RwLock<Tensor>>);

impl Buffer {
    pub fn new(value: Tensor) -> Buffer {
        Buffer(Arc::new(RwLock::new(value)))
    }

    /// The current value (a cheap clone of the tensor handle).
    pub fn get(&self) -> Tensor {
        self.0.read().expect("buffer lock poisoned").clone()
    }

    /// Replace the value. The shape must not change.
    pub fn set(&self, value: Tensor) {
        let mut v = self.0.write().expect("buffer lock poisoned");
        assert_eq!(
            v.shape(),
            value.shape(),
            "Buffer::set: shape {:?} replaced by {:?}",
            v.shape(),
            value.shape()
        );
        *v = value;
    }
}

impl std::fmt::Debug for Buffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Buffer({:?})", self.get())
    }
}

/// A node of a network: it reports its parameters and buffers under dotted
/// names and passes the training flag to every child. Forward passes are
/// inherent methods of each module (see [`Forward`] for a uniform one).
pub trait Module: Send + Sync {
    /// Call `f` on every parameter of this module and its children, each
    /// under `prefix` joined with its dotted path.
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var));

    /// Call `f` on every buffer (running statistics) of the tree.
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer));

    /// Switch training mode on or off, for this module and every child.
    fn set_training(&self, training: bool);

    fn train(&self) {
        self.set_training(true);
    }

    fn eval(&self) {
        self.set_training(false);
    }

    /// Every parameter with its dotted name, in visiting order.
    fn named_params(&self) -> Vec<(String, Var)> {
        let mut out = Vec::new();
        self.visit_params("", &mut |n, p| out.push((n.to_string(), p.clone())));
        out
    }

    /// Every buffer with its dotted name, in visiting order.
    fn named_buffers(&self) -> Vec<(String, Buffer)> {
        let mut out = Vec::new();
        self.visit_buffers("", &mut |n, b| out.push((n.to_string(), b.clone())));
        out
    }

    /// The number of trainable values (elements of all parameters).
    fn num_params(&self) -> usize {
        let mut n = 0;
        self.visit_params("", &mut |_, p| n += p.value().numel());
        n
    }

    /// Parameters and buffers by name: what a checkpoint holds.
    fn state_dict(&self) -> BTreeMap<String, Tensor> {
        let mut out = BTreeMap::new();
        self.visit_params("", &mut |n, p| {
            out.insert(n.to_string(), p.value());
        });
        self.visit_buffers("", &mut |n, b| {
            out.insert(n.to_string(), b.get());
        });
        out
    }

    /// Move every parameter (with its gradient) and buffer to `device`.
    fn to_device(&self, device: Device) {
        self.visit_params("", &mut |_, p| {
            p.set_value(p.value().to_device(device));
            p.set_grad(p.grad().map(|g| g.to_device(device)));
        });
        self.visit_buffers("", &mut |_, b| b.set(b.get().to_device(device)));
    }

    /// Convert every parameter (with its gradient) and buffer to `dtype`
    /// (as PyTorch's `.double()` / `.float()`).
    fn to_dtype(&self, dtype: DType) {
        self.visit_params("", &mut |_, p| {
            p.set_value(p.value().to_dtype(dtype));
            p.set_grad(p.grad().map(|g| g.to_dtype(dtype)));
        });
        self.visit_buffers("", &mut |_, b| b.set(b.get().to_dtype(dtype)));
    }

    /// Drop the gradient of every parameter.
    fn zero_grad(&self) {
        self.visit_params("", &mut |_, p| p.zero_grad());
    }
}

/// A module with a single-input forward pass, for uniform containers.
pub trait Forward: Module {
    fn forward(&self, x: &Var) -> Var;
}

/// An optional child (e.g. a shortcut that exists only when shapes differ)
/// contributes nothing when absent.
impl<M: Module> Module for Option<M> {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        if let Some(m) = self {
            m.visit_params(prefix, f);
        }
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        if let Some(m) = self {
            m.visit_buffers(prefix, f);
        }
    }
    fn set_training(&self, training: bool) {
        if let Some(m) = self {
            m.set_training(training);
        }
    }
}

/// A list of children named "0", "1", … (PyTorch's `ModuleList`).
impl<M: Module> Module for Vec<M> {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        for (i, m) in self.iter().enumerate() {
            m.visit_params(&join(prefix, &i.to_string()), f);
        }
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        for (i, m) in self.iter().enumerate() {
            m.visit_buffers(&join(prefix, &i.to_string()), f);
        }
    }
    fn set_training(&self, training: bool) {
        for m in self {
            m.set_training(training);
        }
    }
}

impl<M: Module + ?Sized> Module for Box<M> {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        (**self).visit_params(prefix, f);
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        (**self).visit_buffers(prefix, f);
    }
    fn set_training(&self, training: bool) {
        (**self).set_training(training);
    }
}

impl<M: Forward + ?Sized> Forward for Box<M> {
    fn forward(&self, x: &Var) -> Var {
        (**self).forward(x)
    }
}

/// Implements [`Module`] for a struct by visiting the listed fields as
/// children, each named after its field (or the string given after `=>`):
///
/// ```
/// use layers::{impl_module, BatchNorm2d, Conv2d, Module};
/// use tensor::Rng;
///
/// struct Cb { conv: Conv2d, bn: BatchNorm2d }
/// layers::impl_module!(Cb { conv, bn });
///
/// struct Block { a: Cb, shortcut: Option<Cb> }
/// layers::impl_module!(Block { a, shortcut => "down" });
///
/// let mut rng = Rng::new(0);
/// let cb = |rng: &mut Rng| Cb { conv: Conv2d::new(4, 4, 1, 1, 0, 1, false, rng), bn: BatchNorm2d::new(4) };
/// let block = Block { a: cb(&mut rng), shortcut: Some(cb(&mut rng)) };
/// let names: Vec<String> = block.named_params().into_iter().map(|(n, _)| n).collect();
/// assert_eq!(names, ["a.conv.weight", "a.bn.weight", "a.bn.bias",
///                    "down.conv.weight", "down.bn.weight", "down.bn.bias"]);
/// ```
#[macro_export]
macro_rules! impl_module {
    (@name $field:ident) => { stringify!($field) };
    (@name $field:ident $name:literal) => { $name };
    ($ty:ty { $($field:ident $(=> $name:literal)?),* $(,)? }) => {
        impl $crate::Module for $ty {
            fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &$crate::Var)) {
                $( $crate::Module::visit_params(
                    &self.$field,
                    &$crate::join(prefix, $crate::impl_module!(@name $field $($name)?)),
                    f,
                ); )*
            }
            fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &$crate::Buffer)) {
                $( $crate::Module::visit_buffers(
                    &self.$field,
                    &$crate::join(prefix, $crate::impl_module!(@name $field $($name)?)),
                    f,
                ); )*
            }
            fn set_training(&self, training: bool) {
                $( $crate::Module::set_training(&self.$field, training); )*
            }
        }
    };
}

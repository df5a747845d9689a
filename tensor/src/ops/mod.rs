//! Tensor operations, one file per family. Each is a method on `Tensor`
//! that dispatches on device and element type to its kernel.

pub(crate) mod avx2;
pub mod batch_norm;
pub mod conv;
pub mod cost_volume;
pub mod elementwise;
pub mod matmul;
pub mod optim;
pub(crate) mod par;
pub mod pool;
pub mod reduce;
pub mod resize;
pub mod shape_ops;
pub mod soft_argmin;
pub mod softmax;
pub mod warp;

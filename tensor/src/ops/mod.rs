//! Tensor operations, one file per family. Each is a method on `Tensor`
//! that dispatches on device and element type to its kernel.

pub mod conv;
pub mod elementwise;
pub mod matmul;
pub mod reduce;
pub mod shape_ops;
pub mod softmax;

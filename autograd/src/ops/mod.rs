//! Differentiable ops, one file per family: each forward call and its
//! vector-Jacobian product side by side.

pub mod conv;
pub mod elementwise;
pub mod loss;
pub mod matmul;
pub mod reduce;
pub mod shape;
pub mod softmax;

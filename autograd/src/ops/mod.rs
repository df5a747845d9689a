//! Differentiable ops, one file per family: each forward call and its
//! vector-Jacobian product side by side.

pub mod batch_norm;
pub mod collective;
pub mod conv;
pub mod conv_grad;
pub mod cost_volume;
pub mod elementwise;
pub mod loss;
pub mod matmul;
pub mod pool;
pub mod reduce;
pub mod resize;
pub mod shape;
pub mod soft_argmin;
pub mod softmax;
pub mod warp;

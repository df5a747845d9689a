//! `tensor`: N-dimensional f32/f64 tensors in contiguous row-major storage,
//! and every numeric kernel of the project (forward and backward). It knows
//! nothing of gradients; `autograd` builds on it.

#[cfg(feature = "cuda")]
pub mod cuda;
pub mod device;
pub mod dtype;
pub mod heap;
pub mod ops;
pub mod rng;
pub mod shape;
mod simd;
pub mod storage;
mod tensor;

pub use device::Device;
pub use dtype::{DType, Element};
pub use ops::batch_norm::ChannelStats;
pub use ops::conv::ConvParams;
pub use ops::cost_volume::View;
pub use ops::elementwise::{BinaryOp, UnaryOp};
pub use ops::matmul::gemm;
pub use ops::optim::adam_update;
pub use ops::pool::MaxPoolIndices;
pub use ops::reduce::ReduceOp;
pub use ops::shape_ops::PadMode;
pub use rng::Rng;
pub use storage::{CpuStorage, Storage};
pub use tensor::{ShapeError, Tensor};

//! `tensor`: N-dimensional f32/f64 tensors in contiguous row-major storage,
//! and every numeric kernel of the project (forward and backward). It knows
//! nothing of gradients; `autograd` builds on it.
//!
//! Ops live a folder per family under `ops/` (a map: `ops/README.md`); the
//! descriptors both backends read in `descriptors`; CPU support under
//! `cpu/`, CUDA support under `cuda/`.

mod cpu;
#[cfg(feature = "cuda")]
pub mod cuda;
pub mod descriptors;
pub mod device;
pub mod dtype;
mod error;
pub mod heap;
pub mod ops;
pub mod rng;
pub mod shape;
pub mod storage;
mod tensor;

pub use descriptors::{BinaryOp, ConvParams, PadMode, ReduceOp, UnaryOp};
pub use device::Device;
pub use dtype::{DType, Element};
pub use error::Error;
pub use ops::batch_norm::ChannelStats;
pub use ops::cost_volume::View;
pub use ops::matmul::gemm;
pub use ops::optim::adam_update;
pub use ops::pool::MaxPoolIndices;
pub use rng::Rng;
pub use storage::{CpuStorage, Storage};
pub use tensor::Tensor;

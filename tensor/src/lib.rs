//! `tensor`: N-dimensional f32/f64 tensors in contiguous row-major storage,
//! and every numeric kernel of the project (forward and backward). It knows
//! nothing of gradients; `autograd` builds on it.
//!
//! The main types: [`Tensor`] (a shape, an element type [`DType`] and a
//! shared handle to its storage on a [`Device`], the CPU or, with the
//! `cuda` feature, a GPU; clones are cheap, ops return new tensors),
//! [`Rng`] (the one seeded random generator, so runs repeat), and the op
//! descriptors ([`ConvParams`], [`UnaryOp`], [`ReduceOp`], …). Shapes
//! broadcast as NumPy's do; dimensions given as `isize` count from the
//! end when negative.
//!
//! ```
//! use tensor::{DType, Rng, Tensor};
//!
//! let a = Tensor::from_vec(vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0], &[2, 3]);
//! let b = Tensor::ones(&[3], DType::F32);
//! let c = a.add(&b); // [3] broadcast over [2, 3]
//! assert_eq!(c.shape(), &[2, 3]);
//! assert_eq!(c.sum(&[-1], false).to_vec::<f32>(), [9.0, 18.0]);
//! assert_eq!(a.matmul(&a.permute(&[1, 0])).to_vec::<f32>(), [14.0, 32.0, 32.0, 77.0]);
//!
//! // The same seed gives the same numbers.
//! let r = |seed| Tensor::randn(&[4], 0.0, 1.0, DType::F64, &mut Rng::new(seed)).to_vec_f64();
//! assert_eq!(r(7), r(7));
//! ```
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

//! `layers`: neural-network modules with named parameters (dotted like
//! PyTorch's), PyTorch's default initialisation, Adam with a step schedule,
//! safetensors checkpoints that load PyTorch state dicts, and
//! [`write_atomic`], through which every file written whole is written.
//!
//! The main types: the [`Module`] trait (a tree of named parameters and
//! buffers: `named_params`, `to_dtype`, `train`/`eval`) and [`Forward`]
//! (a module with one input); the modules [`Conv2d`], [`Conv3d`],
//! [`ConvTranspose3d`], [`BatchNorm2d`], [`BatchNorm3d`], [`LeakyReLU`],
//! the pools and resizes, and [`Sequential`] (its children named `0`,
//! `1`, …); [`impl_module!`] for a struct of modules; [`Adam`] with
//! [`StepLr`]; [`Checkpoint`] and [`checkpoint::save`].
//!
//! ```
//! use autograd::Var;
//! use layers::{Adam, Conv2d, LeakyReLU, Module, Sequential};
//! use tensor::{DType, Rng, Tensor};
//!
//! let mut rng = Rng::new(0);
//! let net = Sequential::new()
//!     .with(Conv2d::new(1, 4, 3, 1, 1, 1, true, &mut rng))
//!     .with(LeakyReLU::new(0.1))
//!     .with(Conv2d::new(4, 1, 3, 1, 1, 1, true, &mut rng));
//! let names: Vec<String> = net.named_params().into_iter().map(|(n, _)| n).collect();
//! assert_eq!(names, ["0.weight", "0.bias", "2.weight", "2.bias"]);
//!
//! // A few Adam steps towards the identity map on one image.
//! let x = Var::constant(Tensor::randn(&[1, 1, 8, 8], 0.0, 1.0, DType::F32, &mut rng));
//! let loss = |net: &Sequential| net.forward(&x).sub(&x).square().mean_all();
//! let mut adam = Adam::new(net.named_params(), 1e-2);
//! let first = loss(&net).value().item();
//! for _ in 0..20 {
//!     adam.zero_grad();
//!     loss(&net).backward().unwrap();
//!     adam.step();
//! }
//! assert!(loss(&net).value().item() < 0.5 * first);
//! ```

pub mod activation;
pub mod atomic_file;
pub mod checkpoint;
pub mod conv;
pub mod init;
pub mod module;
pub mod norm;
pub mod optim;
pub mod parallel;
pub mod pool;
pub mod sequential;
pub mod size;

pub use activation::LeakyReLU;
pub use atomic_file::{remove_dead_temporaries, write_atomic};
pub use autograd::Var;
pub use checkpoint::{Checkpoint, CheckpointError, Mismatch};
pub use conv::{Conv, Conv2d, Conv3d, ConvTranspose3d};
pub use module::{join, Buffer, Forward, Module};
pub use norm::{BatchNorm, BatchNorm2d, BatchNorm3d};
pub use optim::{Adam, StepLr};
pub use pool::{AvgPool2d, MaxPool2d, ResizeBilinear, ResizeLinear, ResizeTrilinear};
pub use sequential::Sequential;
pub use size::Size;

//! `layers`: neural-network modules with named parameters (dotted like
//! PyTorch's), PyTorch's default initialisation, Adam with a step schedule,
//! safetensors checkpoints that load PyTorch state dicts, and
//! [`write_atomic`], through which every file written whole is written.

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
pub use atomic_file::write_atomic;
pub use autograd::Var;
pub use checkpoint::{Checkpoint, CheckpointError, Mismatch};
pub use conv::{Conv, Conv2d, Conv3d, ConvTranspose3d};
pub use module::{join, Buffer, Forward, Module};
pub use norm::{BatchNorm, BatchNorm2d, BatchNorm3d};
pub use optim::{Adam, StepLr};
pub use pool::{AvgPool2d, MaxPool2d, ResizeBilinear, ResizeLinear, ResizeTrilinear};
pub use sequential::Sequential;
pub use size::Size;

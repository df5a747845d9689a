//! DispSegNet: joint stereo disparity and semantic segmentation, trained
//! without disparity ground truth (the model of `tests/spec/SPEC.md`), on
//! the `tensor`, `autograd` and `layers` crates; with its losses, metrics,
//! data sets and the programs of `src/bin`.
//!
//! What it holds, and the main types:
//! - [`model`]: the network, [`model::DispSegNet`] (presets
//!   [`model::Preset::Tiny`] and `Paper`), whose `forward` on a stereo pair
//!   gives [`model::Outputs`]: per view the soft-argmin disparity D_init,
//!   the refined D, class logits and the semantic embedding.
//! - [`loss`]: the unsupervised losses of SPEC §4 as named, weighted terms,
//!   [`loss::Loss`] (the paper's: [`loss::Loss::paper`]), and
//!   [`loss::LossTerm`], the trait a term of your own implements to be
//!   trained, logged, plotted, checkpointed and audited like the built-in
//!   ones.
//! - [`train`]: the training loop ([`train::train`]; [`train::train_with`]
//!   takes extra loss terms), configured by [`train::TrainConfig`], with its
//!   log, curves, checkpoints and data parallelism.
//! - [`audit`]: gradient audits in float64 against central differences:
//!   each loss term into the outputs it reads, the total loss into each
//!   parameter (the `audit` program runs them from the command line).
//! - [`data`] (generated street scenes, KITTI, Cityscapes, a background
//!   loader), [`evaluate`] and [`metrics`] (D1, EPE, mIoU),
//!   [`postprocess`], [`output`] (PNG and PLY writers), [`maps`] (a
//!   pair's maps on disk, as `infer` and `adapt` write them), [`weights`]
//!   (checkpoints and PyTorch `state_dict`s), [`ablation`], [`plot`].
//! - [`Error`]: the library's typed failures, each naming what it is about.
//!
//! The tiny network on a random 64×128 pair, and the paper's loss on its
//! outputs, differentiated into the first convolution's weights:
//!
//! ```
//! use autograd::Var;
//! use dispsegnet::loss::{Loss, LossInputs};
//! use dispsegnet::model::{DispSegNet, Preset};
//! use layers::Module;
//! use tensor::{DType, Rng, Tensor};
//!
//! let model = DispSegNet::preset(Preset::Tiny, 0);
//! let mut rng = Rng::new(1);
//! let mut image = || Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F32, &mut rng);
//! let batch = LossInputs { left: image(), right: image(), labels: None };
//! let out = model.forward(&Var::constant(batch.left.clone()), &Var::constant(batch.right.clone()));
//! assert_eq!(out.left.disp.shape(), [1, 1, 64, 128]);
//!
//! let (total, terms) = Loss::paper().total(&out, &batch);
//! assert!(total.value().item().is_finite());
//! assert_eq!(terms.get("segmentation.left").unwrap().value().item(), 0.0); // no labels
//! total.backward()?;
//! let stem = &model.named_params()[0];
//! assert_eq!(stem.0, "trunk.stem.conv.weight");
//! assert!(stem.1.grad().is_some_and(|g| g.abs().sum_all().item() > 0.0));
//! # Ok::<(), autograd::BackwardError>(())
//! ```

#![warn(missing_docs)]
// Documented item by item: audit, cli, loss, postprocess, train::config
// (every field of TrainConfig with its default), weights. The modules
// marked `allow(missing_docs)` below (and the train submodules marked so
// in train/mod.rs) are not yet.

#[allow(missing_docs)]
pub mod ablation;
pub mod audit;
pub mod cli;
#[allow(missing_docs)]
pub mod data;
mod error;
#[allow(missing_docs)]
pub mod evaluate;
pub mod loss;
pub mod maps;
#[allow(missing_docs)]
pub mod metrics;
#[allow(missing_docs)]
pub mod model;
#[allow(missing_docs)]
pub mod output;
#[allow(missing_docs)]
pub mod plot;
pub mod postprocess;
#[allow(missing_docs)]
pub mod settings;
pub mod train;
pub mod weights;

pub use error::Error;

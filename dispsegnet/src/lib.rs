//! DispSegNet: the model of SPEC.md, its losses, metrics, data sets and programs.

pub mod ablation;
pub mod audit;
pub mod cli;
pub mod data;
mod error;
pub mod evaluate;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod output;
pub mod plot;
pub mod postprocess;
pub mod settings;
pub mod train;
pub mod weights;

pub use error::Error;

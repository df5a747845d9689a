//! DispSegNet: the model of SPEC.md, its losses, metrics, data sets and programs.

pub mod data;
pub mod metrics;
pub mod output;
pub mod plot;

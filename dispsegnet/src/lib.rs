//! DispSegNet: the model of SPEC.md, its losses, metrics, data sets and programs.

pub mod plot;

//! Shared support for the cross-crate tests: the golden-case runner.

pub mod golden;

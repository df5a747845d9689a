//! Shared support for the cross-crate tests: the golden-case runner.

pub mod golden;

/// README.md's code blocks marked `rust`, run as doc-tests by `cargo test`
/// (those marked `sh` are not run).
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeDoctests;

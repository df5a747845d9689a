//! CPU support that every op's host kernels (`ops/<family>/cpu.rs`) build
//! on: parallel chunk loops (`par`), exact SIMD for hot element-wise loops
//! (`simd`), and run-time AVX2 dispatch of generic loops (`avx2`).

pub(crate) mod avx2;
pub(crate) mod par;
pub(crate) mod simd;

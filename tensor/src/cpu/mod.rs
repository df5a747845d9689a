//! CPU support that every op's host kernels (`ops/<family>/cpu.rs`) build
//! on: parallel chunk loops (`par`), run-time choice of the vector width
//! for hot loops (`isa`), and the register clean-up after GEMM (`simd`).

pub(crate) mod isa;
pub(crate) mod par;
pub(crate) mod simd;

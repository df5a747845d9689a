//! Vector-register hygiene after faer's GEMM kernels.

/// faer's AVX-512/AVX2 micro-kernels return with the upper halves of the
/// vector registers dirty; SSE code that runs after them on the same thread
/// (libm's `exp` and `ln`) then pays a state-transition penalty on every
/// instruction (softmax measured 2.5–25× slower). `vzeroupper` clears them;
/// call this after every GEMM.
#[inline]
pub(crate) fn clear_upper_registers() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: AVX is present (checked above), and vzeroupper only
            // clears register halves that hold no live value between calls.
            unsafe { std::arch::x86_64::_mm256_zeroupper() }
        }
    }
}

/// `clear_upper_registers` on every thread of the rayon pool, after a
/// parallel GEMM ran on them.
pub(crate) fn clear_upper_registers_everywhere() {
    rayon::broadcast(|_| clear_upper_registers());
}

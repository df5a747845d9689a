//! Hot element-wise loops through `wide` (run-time-free portable SIMD).
//! Only IEEE-exact operations go through here, so results are bit-identical
//! to the scalar loops; transcendental functions stay on libm for accuracy.

use wide::{f32x8, f64x4};

use crate::descriptors::BinaryOp;

/// Element types with a SIMD path for same-shape binary arithmetic.
pub trait SimdElement: Sized + Copy {
    /// Fill `out[i] = op(a[i], b[i])`; returns false if `op` has no SIMD path.
    fn simd_binary(op: BinaryOp, a: &[Self], b: &[Self], out: &mut [Self]) -> bool;
}

macro_rules! impl_simd {
    ($t:ty, $v:ty, $lanes:expr) => {
        impl SimdElement for $t {
            fn simd_binary(op: BinaryOp, a: &[$t], b: &[$t], out: &mut [$t]) -> bool {
                macro_rules! run {
                    ($f:expr, $s:expr) => {{
                        let n = out.len();
                        let full = n - n % $lanes;
                        let mut i = 0;
                        while i < full {
                            let x =
                                <$v>::from(<[$t; $lanes]>::try_from(&a[i..i + $lanes]).unwrap());
                            let y =
                                <$v>::from(<[$t; $lanes]>::try_from(&b[i..i + $lanes]).unwrap());
                            out[i..i + $lanes].copy_from_slice(&$f(x, y).to_array());
                            i += $lanes;
                        }
                        for j in full..n {
                            out[j] = $s(a[j], b[j]);
                        }
                        true
                    }};
                }
                match op {
                    BinaryOp::Add => run!(|x: $v, y: $v| x + y, |x: $t, y: $t| x + y),
                    BinaryOp::Sub => run!(|x: $v, y: $v| x - y, |x: $t, y: $t| x - y),
                    BinaryOp::Mul => run!(|x: $v, y: $v| x * y, |x: $t, y: $t| x * y),
                    BinaryOp::Div => run!(|x: $v, y: $v| x / y, |x: $t, y: $t| x / y),
                    _ => false,
                }
            }
        }
    };
}

impl_simd!(f32, f32x8, 8);
impl_simd!(f64, f64x4, 4);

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

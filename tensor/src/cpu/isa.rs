//! Run-time choice of the vector width for hot loops the compiler
//! vectorises itself: one generic body, compiled once per instruction set
//! (portable baseline, AVX2+FMA, AVX-512), the widest the CPU has picked
//! by detection. The build needs no `target-cpu` flag, so binaries run
//! anywhere. The bodies use only IEEE-exact operations in a fixed order
//! (Rust never contracts `a * b + c` into a fused multiply-add), so every
//! path gives the same bits; `same_bits_on_every_path` tests it on each
//! path the CPU has. faer picks its own GEMM kernels the same way.

use std::sync::OnceLock;

/// An instruction set a dispatched loop is compiled for.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// The build's baseline target (SSE2 on x86-64).
    Portable,
    /// AVX2 with FMA: 256-bit vectors.
    Avx2,
    /// AVX-512 (F, BW, DQ, VL): 512-bit vectors.
    Avx512,
}

impl Isa {
    /// Whether this CPU can run the path.
    pub(crate) fn supported(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                Isa::Avx2.supported()
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The widest path this CPU has (detected once).
    pub(crate) fn best() -> Isa {
        static BEST: OnceLock<Isa> = OnceLock::new();
        *BEST.get_or_init(|| {
            [Isa::Avx512, Isa::Avx2]
                .into_iter()
                .find(|i| i.supported())
                .unwrap_or(Isa::Portable)
        })
    }

    /// Every path this CPU can run, narrowest first.
    #[cfg(test)]
    pub(crate) fn all_supported() -> Vec<Isa> {
        [Isa::Portable, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|i| i.supported())
            .collect()
    }
}

/// `isa_dispatch!(fn name<T: Bound, …>(args…) -> R = body);` defines
/// `name(isa, args…)`, which runs the `#[inline(always)]` generic function
/// `body` compiled for `isa` (one of `Isa::best()` or, in tests, any
/// supported path; an unsupported one panics). The wide paths clear the
/// vector registers' upper halves on return (`vzeroupper`), as after GEMM:
/// without it the tiny preset's inference measured 20–45 % slower than on
/// the portable path (interleaved runs, load 6.7–6.9).
macro_rules! isa_dispatch {
    ($(#[$m:meta])* fn $name:ident<$($T:ident: $bound:path),+>($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty = $body:ident;) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name<$($T: $bound),+>(isa: $crate::cpu::isa::Isa, $($arg: $ty),*) -> $ret {
            use $crate::cpu::isa::Isa;
            assert!(isa.supported(), "{}: this CPU has no {isa:?}", stringify!($name));
            match isa {
                Isa::Portable => $body($($arg),*),
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => {
                    #[target_feature(enable = "avx2,fma")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn avx2<$($T: $bound),+>($($arg: $ty),*) -> $ret {
                        $body($($arg),*)
                    }
                    // SAFETY: the CPU has AVX2 and FMA, asserted above.
                    let r = unsafe { avx2($($arg),*) };
                    $crate::cpu::simd::clear_upper_registers();
                    r
                }
                #[cfg(target_arch = "x86_64")]
                Isa::Avx512 => {
                    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn avx512<$($T: $bound),+>($($arg: $ty),*) -> $ret {
                        $body($($arg),*)
                    }
                    // SAFETY: the CPU has AVX-512 F/BW/DQ/VL, asserted above.
                    let r = unsafe { avx512($($arg),*) };
                    $crate::cpu::simd::clear_upper_registers();
                    r
                }
                #[cfg(not(target_arch = "x86_64"))]
                _ => unreachable!("only the portable path exists off x86-64"),
            }
        }
    };
}

pub(crate) use isa_dispatch;

//! Run-time SIMD dispatch for hot loops the compiler vectorises itself:
//! the same generic body compiled twice, once for the baseline target and
//! once with AVX2 enabled, picked by CPU detection (no `target-cpu` flag in
//! the build, so binaries run anywhere). Both copies compute in the same
//! order (no fused multiply-add), so their results are identical.

/// `avx2_dispatch!(fn name<T: Bound>(args…) -> R = body);` defines `name`, which
/// calls the `#[inline(always)]` generic function `body` through an AVX2
/// copy when the CPU has AVX2.
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* fn $name:ident<$T:ident: $bound:path>($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty = $body:ident;) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        fn $name<$T: $bound>($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn fast<$T: $bound>($($arg: $ty),*) -> $ret {
                    $body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    return unsafe { fast($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

pub(crate) use avx2_dispatch;

//! The machine's measured FMA peak: a tight loop of independent fused
//! multiply-adds on every lane of the widest vectors the CPU has (AVX-512
//! or AVX2+FMA, picked at run time), on one thread or on several at once.
//! The convolution benchmarks print their throughput as a share of it.

use std::hint::black_box;
use std::time::{Duration, Instant};

/// Independent accumulators: enough to cover the FMA latency on both
/// pipes (Zen 2: 5 cycles × 2 pipes; Intel: 4 × 2).
const CHAINS: usize = 12;

/// The vector width the peak loop runs at, by what the CPU has.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Width {
    Avx512,
    Avx2,
}

impl Width {
    /// The widest FMA the CPU has, if any.
    pub fn detect() -> Option<Width> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Some(Width::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Some(Width::Avx2);
            }
        }
        None
    }

    /// f32 lanes per vector.
    pub fn lanes(self) -> usize {
        match self {
            Width::Avx512 => 16,
            Width::Avx2 => 8,
        }
    }

    /// Floating-point operations of `fma_loop(iters)`: 2 per lane per FMA.
    pub fn flops(self, iters: u64) -> f64 {
        2.0 * (CHAINS * self.lanes()) as f64 * iters as f64
    }

    /// Run `iters` rounds of `CHAINS` FMAs; returns a value that depends on
    /// all of them, so none is optimised away.
    pub fn fma_loop(self, iters: u64) -> f32 {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `detect` returned this width, so the CPU has its features.
        unsafe {
            match self {
                Width::Avx512 => x86::fma512(iters),
                Width::Avx2 => x86::fma256(iters),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = iters;
            unreachable!("no FMA width is detected off x86-64")
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;
    use std::hint::black_box;

    use super::CHAINS;

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn fma256(iters: u64) -> f32 {
        let a = _mm256_set1_ps(black_box(0.999_999));
        let b = _mm256_set1_ps(black_box(1e-7));
        let mut acc = [_mm256_set1_ps(black_box(1.0)); CHAINS];
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = _mm256_fmadd_ps(*v, a, b);
            }
        }
        let mut s = acc[0];
        for v in &acc[1..] {
            s = _mm256_add_ps(s, *v);
        }
        _mm256_cvtss_f32(s)
    }

    #[target_feature(enable = "avx512f")]
    pub unsafe fn fma512(iters: u64) -> f32 {
        let a = _mm512_set1_ps(black_box(0.999_999));
        let b = _mm512_set1_ps(black_box(1e-7));
        let mut acc = [_mm512_set1_ps(black_box(1.0)); CHAINS];
        for _ in 0..iters {
            for v in acc.iter_mut() {
                *v = _mm512_fmadd_ps(*v, a, b);
            }
        }
        let mut s = acc[0];
        for v in &acc[1..] {
            s = _mm512_add_ps(s, *v);
        }
        _mm512_reduce_add_ps(s)
    }
}

/// GFLOP/s of `threads` threads each running `iters` rounds of the loop at
/// the same time (wall time of the slowest).
pub fn gflops(width: Width, threads: usize, iters: u64) -> f64 {
    let t = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(move || black_box(width.fma_loop(black_box(iters))));
        }
    });
    width.flops(iters) * threads as f64 / t.elapsed().as_secs_f64() / 1e9
}

/// The best of a few short measurements of the peak on `threads` threads
/// (the best, as the machine may be shared); None without FMA.
pub fn measured_peak(threads: usize) -> Option<(Width, f64)> {
    let width = Width::detect()?;
    // About 0.1 s per measurement at a few GHz.
    let iters = 40_000_000;
    let deadline = Instant::now() + Duration::from_millis(600);
    let mut best = 0f64;
    while best == 0.0 || Instant::now() < deadline {
        best = best.max(gflops(width, threads, iters));
    }
    Some((width, best))
}

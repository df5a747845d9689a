//! The f64 sums behind batch-norm: Σx, Σ(x − m)² and (Σg, Σg·(x − m)) over
//! f32 or f64 slices. Element `i` goes to partial sum `i % 8`; the eight
//! partial sums, then the tail, are added in order at the end, so every
//! code path gives the same result. For f32 on a CPU with AVX2 the
//! widening to f64 is done eight values at a time with intrinsics (the
//! compiler leaves it scalar otherwise).

use crate::dtype::Element;

/// Element types whose f64 sums have a dedicated path.
pub(crate) trait F64Sums: Element {
    fn sum_f64(x: &[Self]) -> f64;
    fn sum_sq_dev(x: &[Self], m: f64) -> f64;
    fn sums_g_gx(g: &[Self], x: &[Self], m: f64) -> (f64, f64);
}

#[inline(always)]
fn lanes_sum<T: Element>(x: &[T]) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().map(|v| v.to_f64_lossy()).sum();
    for c in chunks {
        for j in 0..8 {
            acc[j] += c[j].to_f64_lossy();
        }
    }
    acc.iter().sum::<f64>() + rest
}

#[inline(always)]
fn lanes_sum_sq_dev<T: Element>(x: &[T], m: f64) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest: f64 = chunks
        .remainder()
        .iter()
        .map(|v| (v.to_f64_lossy() - m) * (v.to_f64_lossy() - m))
        .sum();
    for c in chunks {
        for j in 0..8 {
            let d = c[j].to_f64_lossy() - m;
            acc[j] += d * d;
        }
    }
    acc.iter().sum::<f64>() + rest
}

#[inline(always)]
fn lanes_sums_g_gx<T: Element>(g: &[T], x: &[T], m: f64) -> (f64, f64) {
    let mut sg = [0f64; 8];
    let mut sgx = [0f64; 8];
    let gc = g.chunks_exact(8);
    let xc = x.chunks_exact(8);
    let (mut rg, mut rgx) = (0.0, 0.0);
    for (&gv, &xv) in gc.remainder().iter().zip(xc.remainder()) {
        rg += gv.to_f64_lossy();
        rgx += gv.to_f64_lossy() * (xv.to_f64_lossy() - m);
    }
    for (a, b) in gc.zip(xc) {
        for j in 0..8 {
            let gv = a[j].to_f64_lossy();
            sg[j] += gv;
            sgx[j] += gv * (b[j].to_f64_lossy() - m);
        }
    }
    (sg.iter().sum::<f64>() + rg, sgx.iter().sum::<f64>() + rgx)
}

impl F64Sums for f64 {
    fn sum_f64(x: &[f64]) -> f64 {
        lanes_sum(x)
    }
    fn sum_sq_dev(x: &[f64], m: f64) -> f64 {
        lanes_sum_sq_dev(x, m)
    }
    fn sums_g_gx(g: &[f64], x: &[f64], m: f64) -> (f64, f64) {
        lanes_sums_g_gx(g, x, m)
    }
}

#[cfg(target_arch = "x86_64")]
fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

impl F64Sums for f32 {
    fn sum_f64(x: &[f32]) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU supports AVX2.
            return unsafe { avx2::sum(x) };
        }
        lanes_sum(x)
    }
    fn sum_sq_dev(x: &[f32], m: f64) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU supports AVX2.
            return unsafe { avx2::sum_sq_dev(x, m) };
        }
        lanes_sum_sq_dev(x, m)
    }
    fn sums_g_gx(g: &[f32], x: &[f32], m: f64) -> (f64, f64) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU supports AVX2.
            return unsafe { avx2::sums_g_gx(g, x, m) };
        }
        lanes_sums_g_gx(g, x, m)
    }
}

/// The same sums as the `lanes_*` functions, partial sum `j` of the eight
/// held in lane `j % 4` of register `j / 4`.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Eight f32 from `p` as f64: values 0..4 and 4..8.
    #[inline(always)]
    unsafe fn load8(p: *const f32) -> (__m256d, __m256d) {
        let v = _mm256_loadu_ps(p);
        (
            _mm256_cvtps_pd(_mm256_castps256_ps128(v)),
            _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v)),
        )
    }

    /// The eight partial sums added in order.
    #[inline(always)]
    unsafe fn total(lo: __m256d, hi: __m256d) -> f64 {
        let mut a = [0f64; 8];
        _mm256_storeu_pd(a.as_mut_ptr(), lo);
        _mm256_storeu_pd(a.as_mut_ptr().add(4), hi);
        a.iter().sum()
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sum(x: &[f32]) -> f64 {
        let full = x.len() / 8 * 8;
        let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let mut i = 0;
        while i < full {
            let (a, b) = load8(x.as_ptr().add(i));
            lo = _mm256_add_pd(lo, a);
            hi = _mm256_add_pd(hi, b);
            i += 8;
        }
        let rest: f64 = x[full..].iter().map(|&v| v as f64).sum();
        total(lo, hi) + rest
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sum_sq_dev(x: &[f32], m: f64) -> f64 {
        let full = x.len() / 8 * 8;
        let mv = _mm256_set1_pd(m);
        let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let mut i = 0;
        while i < full {
            let (a, b) = load8(x.as_ptr().add(i));
            let (a, b) = (_mm256_sub_pd(a, mv), _mm256_sub_pd(b, mv));
            lo = _mm256_add_pd(lo, _mm256_mul_pd(a, a));
            hi = _mm256_add_pd(hi, _mm256_mul_pd(b, b));
            i += 8;
        }
        let rest: f64 = x[full..]
            .iter()
            .map(|&v| (v as f64 - m) * (v as f64 - m))
            .sum();
        total(lo, hi) + rest
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sums_g_gx(g: &[f32], x: &[f32], m: f64) -> (f64, f64) {
        assert_eq!(g.len(), x.len());
        let full = x.len() / 8 * 8;
        let mv = _mm256_set1_pd(m);
        let (mut glo, mut ghi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let (mut xlo, mut xhi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let mut i = 0;
        while i < full {
            let (ga, gb) = load8(g.as_ptr().add(i));
            let (xa, xb) = load8(x.as_ptr().add(i));
            glo = _mm256_add_pd(glo, ga);
            ghi = _mm256_add_pd(ghi, gb);
            xlo = _mm256_add_pd(xlo, _mm256_mul_pd(ga, _mm256_sub_pd(xa, mv)));
            xhi = _mm256_add_pd(xhi, _mm256_mul_pd(gb, _mm256_sub_pd(xb, mv)));
            i += 8;
        }
        let (mut rg, mut rgx) = (0.0, 0.0);
        for (&gv, &xv) in g[full..].iter().zip(&x[full..]) {
            rg += gv as f64;
            rgx += gv as f64 * (xv as f64 - m);
        }
        (total(glo, ghi) + rg, total(xlo, xhi) + rgx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// The AVX2 sums equal the portable ones bit for bit, tails included.
    #[test]
    fn avx2_sums_match_the_portable_path() {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            let mut rng = Rng::new(3);
            for len in [0, 5, 8, 13, 64, 1001] {
                let x: Vec<f32> = (0..len).map(|_| rng.next_normal() as f32 + 3.0).collect();
                let g: Vec<f32> = (0..len).map(|_| rng.next_normal() as f32).collect();
                // SAFETY: the CPU supports AVX2.
                unsafe {
                    assert_eq!(avx2::sum(&x), lanes_sum(&x));
                    assert_eq!(avx2::sum_sq_dev(&x, 2.9), lanes_sum_sq_dev(&x, 2.9));
                    assert_eq!(avx2::sums_g_gx(&g, &x, 2.9), lanes_sums_g_gx(&g, &x, 2.9));
                }
            }
        }
    }
}

//! The fused soft argmin on the host: per row of pixels, the softmax
//! statistics over the interpolated levels, then the expectation.

use crate::cpu::par::build_chunks;
use crate::dtype::Element;
use crate::ops::resize::cpu::source_coord;

/// The two taps (lower level, upper level, weight of the upper) of each of
/// the `d` output disparities, half-pixel centres as the resize uses.
pub(crate) fn level_taps(levels: usize, d: usize) -> Vec<(usize, usize, f64)> {
    (0..d)
        .map(|i| {
            let s = source_coord(levels, d, false, i);
            let l0 = (s.floor() as usize).min(levels - 1);
            let lambda = (s - l0 as f64).clamp(0.0, 1.0);
            (l0, (l0 + 1).min(levels - 1), lambda)
        })
        .collect()
}

/// One row of pixels: the softmax's normaliser `s` of −cost over the `D`
/// levels, and the expected level `e`.
struct RowStats<T> {
    s: Vec<T>,
    e: Vec<T>,
}

/// The costs of level `d` along one row: `(1 − λ)·x[l0] + λ·x[l1]`, the
/// two source rows cut to the row's `w` pixels (so the loops vectorise).
#[inline(always)]
fn level_rows<T: Element>(
    x: &[T],
    plane: usize,
    w: usize,
    tap: (usize, usize, T, T),
) -> (&[T], &[T], T, T) {
    let (l0, l1, w0, w1) = tap;
    (&x[l0 * plane..][..w], &x[l1 * plane..][..w], w0, w1)
}

fn typed_taps<T: Element>(levels: usize, d: usize) -> Vec<(usize, usize, T, T)> {
    level_taps(levels, d)
        .into_iter()
        .map(|(l0, l1, lambda)| {
            let c = T::from_f64_lossy;
            (l0, l1, c(1.0 - lambda), c(lambda))
        })
        .collect()
}

/// `x` starts at this row's first pixel of level 0; levels are `plane`
/// apart. `p` (`D × w`, level-major) receives each level's unnormalised
/// softmax term `exp(−cost − max)`, which the backward reuses.
fn row_stats<T: Element>(
    x: &[T],
    plane: usize,
    w: usize,
    taps: &[(usize, usize, T, T)],
    p: &mut [T],
) -> RowStats<T> {
    let mut m = vec![T::neg_infinity(); w];
    for &tap in taps {
        let (x0, x1, w0, w1) = level_rows(x, plane, w, tap);
        for ((mj, &a), &b) in m.iter_mut().zip(x0).zip(x1) {
            *mj = mj.max(-(w0 * a + w1 * b));
        }
    }
    let (mut s, mut t) = (vec![T::zero(); w], vec![T::zero(); w]);
    for ((d, &tap), pd) in taps.iter().enumerate().zip(p.chunks_exact_mut(w)) {
        let (x0, x1, w0, w1) = level_rows(x, plane, w, tap);
        for (((pj, &a), &b), &mj) in pd.iter_mut().zip(x0).zip(x1).zip(&m) {
            *pj = (-(w0 * a + w1 * b) - mj).exp();
        }
        let level = T::from_f64_lossy(d as f64);
        for ((sj, tj), &pj) in s.iter_mut().zip(t.iter_mut()).zip(pd.iter()) {
            *sj += pj;
            *tj += level * pj;
        }
    }
    let e = t.iter().zip(&s).map(|(&t, &s)| t / s).collect();
    RowStats { s, e }
}

pub(crate) fn forward_kernel<T: Element>(
    x: &[T],
    shape: (usize, usize, usize, usize),
    d: usize,
) -> Vec<T> {
    let (n, levels, h, w) = shape;
    let taps = typed_taps::<T>(levels, d);
    let plane = h * w;
    build_chunks(n * h * w, w, n * d * h * w, |row, out| {
        let (b, y) = (row / h, row % h);
        let xr = &x[b * levels * plane + y * w..];
        let mut p = vec![T::zero(); d * w];
        out.copy_from_slice(&row_stats(xr, plane, w, &taps, &mut p).e);
    })
}

pub(crate) fn backward_kernel<T: Element>(
    x: &[T],
    g: &[T],
    shape: (usize, usize, usize, usize),
    d: usize,
) -> Vec<T> {
    let (n, levels, h, w) = shape;
    let taps = typed_taps::<T>(levels, d);
    let plane = h * w;
    // Row (b, y) touches only row y of image b's L planes: the rows are
    // built in parallel, each level-major (`L×W`), then moved into the
    // planes. (Parallel over images alone left batch 1 on one thread.)
    let rows = build_chunks(n * h * levels * w, levels * w, n * d * h * w, |row, out| {
        let (b, y) = (row / h, row % h);
        let xr = &x[b * levels * plane + y * w..];
        let mut p = vec![T::zero(); d * w];
        let st = row_stats(xr, plane, w, &taps, &mut p);
        let gr = &g[row * w..(row + 1) * w];
        for ((dd, &(l0, l1, w0, w1)), pd) in taps.iter().enumerate().zip(p.chunks_exact(w)) {
            let level = T::from_f64_lossy(dd as f64);
            for j in 0..w {
                let p = pd[j] / st.s[j];
                // d E / d cost_d = −p_d·(d − E)
                let q = -gr[j] * p * (level - st.e[j]);
                out[l0 * w + j] += w0 * q;
                out[l1 * w + j] += w1 * q;
            }
        }
    });
    // Output row r is row y of plane l of image b: r = (b·L + l)·H + y.
    build_chunks(n * levels * plane, w, n * levels * plane, |r, out| {
        let (b, l, y) = (r / (levels * h), (r / h) % levels, r % h);
        let start = ((b * h + y) * levels + l) * w;
        out.copy_from_slice(&rows[start..start + w]);
    })
}

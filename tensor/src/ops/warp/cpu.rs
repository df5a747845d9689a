//! The horizontal warp on the host: forward and both gradients, parallel
//! over rows.

use crate::cpu::par::build_chunks;
use crate::dtype::Element;

/// Where column `x` samples: the left neighbour `x0`, the fraction towards
/// `x0 + 1`, and whether the position lies strictly inside `(0, W − 1)`.
/// A clamped position samples one pixel exactly and passes no gradient to
/// the disparity (as grid_sample's border clamp).
#[inline(always)]
pub(super) fn sample<T: Element>(x: usize, d: T, sign: T, last: T, w: usize) -> (usize, T, bool) {
    let p = T::from_f64_lossy(x as f64) + sign * d;
    if p > T::zero() && p < last {
        let x0 = p.to_f64_lossy() as usize;
        (x0, p - T::from_f64_lossy(x0 as f64), true)
    } else if p >= last {
        (w - 1, T::zero(), false)
    } else {
        (0, T::zero(), false)
    }
}

/// The warped image (`img` is `N×C×H×W`, `d` the `N×1×H×W` disparity).
pub(crate) fn warp<T: Element>(
    img: &[T],
    d: &[T],
    (c, h, w): (usize, usize, usize),
    sign: f64,
) -> Vec<T> {
    let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
    build_chunks(img.len(), w, 2 * img.len(), |r, row: &mut [T]| {
        let (n, y) = (r / (c * h), r % h);
        let src = &img[r * w..(r + 1) * w];
        let dr = &d[(n * h + y) * w..(n * h + y + 1) * w];
        for (x, (o, &dv)) in row.iter_mut().zip(dr).enumerate() {
            let (x0, f, inside) = sample(x, dv, s, last, w);
            let x1 = x0 + inside as usize;
            *o = (T::one() - f) * src[x0] + f * src[x1];
        }
    })
}

/// The adjoint of a map that reads each output column `x` from the two
/// neighbours of its sample: `weights(f, inside)` gives what goes to `x0`
/// and `x0 + 1` per unit of `g` (the second only where the sample lies
/// inside). Shared by the warp's image gradient and the slope's adjoint.
pub(super) fn scatter_to_neighbours<T: Element>(
    g: &[T],
    d: &[T],
    (c, h, w): (usize, usize, usize),
    sign: f64,
    weights: impl Fn(T, bool) -> (T, T) + Sync,
) -> Vec<T> {
    let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
    build_chunks(g.len(), w, 2 * g.len(), |r, row: &mut [T]| {
        let (n, y) = (r / (c * h), r % h);
        let gr = &g[r * w..(r + 1) * w];
        let dr = &d[(n * h + y) * w..(n * h + y + 1) * w];
        for (x, (&gv, &dv)) in gr.iter().zip(dr).enumerate() {
            let (x0, f, inside) = sample(x, dv, s, last, w);
            let (w0, w1) = weights(f, inside);
            row[x0] += w0 * gv;
            if inside {
                row[x0 + 1] += w1 * gv;
            }
        }
    })
}

/// The image gradient of `warp` given the output gradient `g`.
pub(crate) fn warp_backward_image<T: Element>(
    g: &[T],
    d: &[T],
    dims: (usize, usize, usize),
    sign: f64,
) -> Vec<T> {
    scatter_to_neighbours(g, d, dims, sign, |f, _| (T::one() - f, f))
}

/// The disparity gradient of `warp` at image `img` given the output
/// gradient `gs`.
pub(crate) fn warp_backward_disp<T: Element>(
    img: &[T],
    d: &[T],
    gs: &[T],
    (c, h, w): (usize, usize, usize),
    sign: f64,
) -> Vec<T> {
    let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
    build_chunks(d.len(), w, 3 * img.len(), |r, row: &mut [T]| {
        let (n, y) = (r / h, r % h);
        let dr = &d[r * w..(r + 1) * w];
        for (x, (o, &dv)) in row.iter_mut().zip(dr).enumerate() {
            let (x0, _, inside) = sample(x, dv, s, last, w);
            if !inside {
                continue;
            }
            let mut acc = T::zero();
            for ch in 0..c {
                let base = ((n * c + ch) * h + y) * w;
                acc += gs[base + x] * (img[base + x0 + 1] - img[base + x0]);
            }
            *o = acc * s;
        }
    })
}

//! Linear resizing on the host: one 1-D linear map per spatial axis,
//! applied one after the other, in parallel over rows.

use crate::cpu::par::build_chunks;
use crate::dtype::Element;
use crate::tensor::Tensor;

/// A linear map along one axis: output `i` is `Σ weight[k]·input[src[k]]`
/// over `k` in `start[i]..start[i + 1]`.
#[derive(Clone, Debug)]
struct AxisMap {
    in_len: usize,
    out_len: usize,
    start: Vec<usize>,
    src: Vec<usize>,
    weight: Vec<f64>,
}

/// PyTorch's `area_pixel_compute_scale` and `area_pixel_compute_source_index`
/// (linear, not cubic): the source coordinate of output index `i`.
pub(crate) fn source_coord(in_len: usize, out_len: usize, align_corners: bool, i: usize) -> f64 {
    if align_corners {
        let scale = if out_len > 1 {
            (in_len - 1) as f64 / (out_len - 1) as f64
        } else {
            0.0
        };
        scale * i as f64
    } else {
        let scale = in_len as f64 / out_len as f64;
        (scale * (i as f64 + 0.5) - 0.5).max(0.0)
    }
}

impl AxisMap {
    /// The two interpolation taps of every output index.
    fn interpolate(in_len: usize, out_len: usize, align_corners: bool) -> AxisMap {
        let mut map = AxisMap {
            in_len,
            out_len,
            start: Vec::with_capacity(out_len + 1),
            src: Vec::with_capacity(2 * out_len),
            weight: Vec::with_capacity(2 * out_len),
        };
        map.start.push(0);
        for i in 0..out_len {
            let s = source_coord(in_len, out_len, align_corners, i);
            let i0 = (s.floor() as usize).min(in_len - 1);
            let lambda = (s - i0 as f64).clamp(0.0, 1.0);
            let i1 = (i0 + 1).min(in_len - 1);
            map.src.extend([i0, i1]);
            map.weight.extend([1.0 - lambda, lambda]);
            map.start.push(map.src.len());
        }
        map
    }

    /// The transposed map (input and output exchanged).
    fn transpose(&self) -> AxisMap {
        let mut count = vec![0usize; self.in_len + 1];
        for &j in &self.src {
            count[j + 1] += 1;
        }
        for j in 0..self.in_len {
            count[j + 1] += count[j];
        }
        let start = count.clone();
        let mut fill = count;
        let mut src = vec![0; self.src.len()];
        let mut weight = vec![0.0; self.src.len()];
        for i in 0..self.out_len {
            for k in self.start[i]..self.start[i + 1] {
                let j = self.src[k];
                src[fill[j]] = i;
                weight[fill[j]] = self.weight[k];
                fill[j] += 1;
            }
        }
        AxisMap {
            in_len: self.out_len,
            out_len: self.in_len,
            start,
            src,
            weight,
        }
    }

    /// Apply along the middle axis of `x` viewed as `[outer, in_len, inner]`.
    fn apply<T: Element>(&self, x: &[T], outer: usize, inner: usize) -> Vec<T> {
        let w: Vec<T> = self.weight.iter().map(|&v| T::from_f64_lossy(v)).collect();
        let len = outer * self.out_len * inner;
        let work = len + x.len();
        if inner == 1 {
            // Forward maps have two taps per output: a direct loop.
            let two = self.start.iter().enumerate().all(|(i, &k)| k == 2 * i);
            build_chunks(len, self.out_len, work, |o, row: &mut [T]| {
                let xr = &x[o * self.in_len..(o + 1) * self.in_len];
                if two {
                    let taps = self.src.chunks_exact(2).zip(w.chunks_exact(2));
                    for (y, (j, wt)) in row.iter_mut().zip(taps) {
                        *y = wt[0] * xr[j[0]] + wt[1] * xr[j[1]];
                    }
                    return;
                }
                for (i, y) in row.iter_mut().enumerate() {
                    let taps = self.start[i]..self.start[i + 1];
                    *y = taps
                        .map(|k| w[k] * xr[self.src[k]])
                        .fold(T::zero(), |a, b| a + b);
                }
            })
        } else {
            build_chunks(len, inner, work, |r, row: &mut [T]| {
                let (o, i) = (r / self.out_len, r % self.out_len);
                let line = |j: usize| &x[(o * self.in_len + j) * inner..][..inner];
                let taps = self.start[i]..self.start[i + 1];
                let (src, wt) = (&self.src[taps.clone()], &w[taps]);
                // The first two taps in one fused pass, any others added on.
                let fused = src.len().min(2);
                match *src {
                    [a, b, ..] => {
                        let (a, b, wa, wb) = (line(a), line(b), wt[0], wt[1]);
                        for ((y, &u), &v) in row.iter_mut().zip(a).zip(b) {
                            *y = wa * u + wb * v;
                        }
                    }
                    [a] => {
                        for (y, &u) in row.iter_mut().zip(line(a)) {
                            *y = wt[0] * u;
                        }
                    }
                    [] => {}
                }
                for (&j, &wk) in src[fused..].iter().zip(&wt[fused..]) {
                    for (y, &u) in row.iter_mut().zip(line(j)) {
                        *y += wk * u;
                    }
                }
            })
        }
    }
}

/// Apply each `(axis, map)` in turn.
fn run_passes(t: &Tensor, passes: &[(usize, AxisMap)]) -> Tensor {
    let mut cur = t.clone();
    for (axis, map) in passes {
        let shape = cur.shape().to_vec();
        debug_assert_eq!(shape[*axis], map.in_len);
        let outer: usize = shape[..*axis].iter().product();
        let inner: usize = shape[axis + 1..].iter().product();
        let mut next = shape.clone();
        next[*axis] = map.out_len;
        cur = crate::dispatch_dtype!(cur.dtype(), T => {
            Tensor::from_vec(map.apply(cur.as_slice::<T>(), outer, inner), &next)
        });
    }
    cur
}

/// The forward maps of the axes that change size, with each axis's
/// output/input ratio.
fn forward_maps(
    input: &[usize],
    size: &[usize],
    align_corners: bool,
) -> Vec<(f64, usize, AxisMap)> {
    (0..size.len())
        .filter(|&a| input[a + 2] != size[a])
        .map(|a| {
            let (i, o) = (input[a + 2], size[a]);
            (
                o as f64 / i as f64,
                a + 2,
                AxisMap::interpolate(i, o, align_corners),
            )
        })
        .collect()
}

/// `x` resized linearly to `size` (its spatial sizes).
pub(crate) fn resize(x: &Tensor, size: &[usize], align_corners: bool) -> Tensor {
    let mut maps = forward_maps(x.shape(), size, align_corners);
    // Shrinking axes first keeps the intermediate tensors small.
    maps.sort_by(|a, b| a.0.total_cmp(&b.0));
    let passes: Vec<(usize, AxisMap)> = maps.into_iter().map(|(_, a, m)| (a, m)).collect();
    run_passes(x, &passes)
}

/// The gradient of `resize` for an input of shape `input_shape`, given the
/// output gradient `g`.
pub(crate) fn resize_backward(g: &Tensor, input_shape: &[usize], align_corners: bool) -> Tensor {
    let mut maps = forward_maps(input_shape, &g.shape()[2..], align_corners);
    // The transposed maps shrink by the forward ratio: largest first.
    maps.sort_by(|a, b| b.0.total_cmp(&a.0));
    let passes: Vec<(usize, AxisMap)> = maps
        .into_iter()
        .map(|(_, a, m)| (a, m.transpose()))
        .collect();
    run_passes(g, &passes)
}

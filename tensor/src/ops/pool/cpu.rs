//! Pooling on the host, plane by plane in parallel.

use num_traits::Zero;

use crate::cpu::par::{build_chunks, for_each_chunk2};
use crate::descriptors::Pool2d;
use crate::dtype::Element;
use crate::tensor::Tensor;

// The plane kernels work one output row at a time: for every input row and
// kernel column they update all outputs of the row, visiting each output's
// window in PyTorch's row-major order, so each output's chain of updates
// runs independently of its neighbours' and the loops pipeline.

/// Window `(oh, ow)` scanned as PyTorch does: row-major, the first maximum
/// wins, a NaN wins and propagates, the index starting at the window's
/// first element.
fn max_window<T: Element>(p: &Pool2d, x: &[T], oh: usize, ow: usize) -> (T, u32) {
    let wi = p.w.input;
    let ((hs, he), (ws, we)) = (p.h.clipped(oh), p.w.clipped(ow));
    let (mut best, mut at) = (T::neg_infinity(), hs * wi + ws);
    for ih in hs..he {
        for iw in ws..we {
            let v = x[ih * wi + iw];
            if v > best || v.is_nan() {
                best = v;
                at = ih * wi + iw;
            }
        }
    }
    (best, at as u32)
}

/// Two sweeps per output row with no data-dependent branch (random data
/// would mispredict most of them): the maxima, then the index of each
/// maximum's first occurrence (the window visited in reverse order, the
/// last match kept). A row holding a NaN is redone by `max_window`.
fn max_plane<T: Element>(p: &Pool2d, x: &[T], y: &mut [T], idx: &mut [u32]) {
    let (wi, wo, s) = (p.w.input, p.w.output, p.w.stride);
    for oh in 0..p.h.output {
        let (hs, he) = p.h.clipped(oh);
        let yr = &mut y[oh * wo..(oh + 1) * wo];
        let ir = &mut idx[oh * wo..(oh + 1) * wo];
        yr.fill(T::neg_infinity());
        let mut nan = false;
        for ih in hs..he {
            let row = &x[ih * wi..(ih + 1) * wi];
            for kw in 0..p.w.kernel {
                let (outs, first) = p.w.reading(kw);
                if outs.is_empty() {
                    continue;
                }
                for (j, b) in yr[outs].iter_mut().enumerate() {
                    let v = row[first + j * s];
                    *b = if v > *b { v } else { *b };
                    nan |= v.is_nan();
                }
            }
        }
        if nan {
            for ow in 0..wo {
                (yr[ow], ir[ow]) = max_window(p, x, oh, ow);
            }
            continue;
        }
        for (ow, at) in ir.iter_mut().enumerate() {
            *at = (hs * wi + p.w.clipped(ow).0) as u32;
        }
        for ih in (hs..he).rev() {
            let row = &x[ih * wi..(ih + 1) * wi];
            for kw in (0..p.w.kernel).rev() {
                let (outs, first) = p.w.reading(kw);
                if outs.is_empty() {
                    continue;
                }
                let (yr, ir) = (&yr[outs.clone()], &mut ir[outs]);
                for (j, (at, &b)) in ir.iter_mut().zip(yr).enumerate() {
                    let pos = (ih * wi + first + j * s) as u32;
                    let hit = ((row[first + j * s] == b) as u32).wrapping_neg();
                    *at = (*at & !hit) | (pos & hit);
                }
            }
        }
    }
}

/// Average pooling divides window `(oh, ow)` by its row count times its
/// column count: padded zeros count (count_include_pad), the ceil-mode
/// overhang does not. The column counts, computed once per call.
fn column_counts<T: Element>(p: &Pool2d) -> Vec<T> {
    (0..p.w.output)
        .map(|ow| {
            let (ws, we) = p.w.padded(ow);
            T::from_f64_lossy((we - ws) as f64)
        })
        .collect()
}

/// The row count of output row `oh`'s windows (see `column_counts`).
fn row_count<T: Element>(p: &Pool2d, oh: usize) -> T {
    let (hs, he) = p.h.padded(oh);
    T::from_f64_lossy((he - hs) as f64)
}

/// `out[j] += row[first + j·stride]` over `out`: plain slices at stride 1,
/// so the loop vectorises.
#[inline(always)]
fn add_strided<T: Element>(out: &mut [T], row: &[T], first: usize, stride: usize) {
    if stride == 1 {
        let n = out.len();
        for (o, &v) in out.iter_mut().zip(&row[first..first + n]) {
            *o += v;
        }
    } else {
        for (o, &v) in out.iter_mut().zip(row[first..].iter().step_by(stride)) {
            *o += v;
        }
    }
}

fn avg_plane<T: Element>(p: &Pool2d, columns: &[T], x: &[T], y: &mut [T]) {
    let (wi, wo, s) = (p.w.input, p.w.output, p.w.stride);
    for oh in 0..p.h.output {
        let (hs, he) = p.h.clipped(oh);
        let yr = &mut y[oh * wo..(oh + 1) * wo];
        for ih in hs..he {
            let row = &x[ih * wi..(ih + 1) * wi];
            for kw in 0..p.w.kernel {
                let (outs, first) = p.w.reading(kw);
                if !outs.is_empty() {
                    add_strided(&mut yr[outs], row, first, s);
                }
            }
        }
        let rows = row_count::<T>(p, oh);
        for (o, &c) in yr.iter_mut().zip(columns) {
            *o /= rows * c;
        }
    }
}

fn avg_plane_backward<T: Element>(p: &Pool2d, columns: &[T], g: &[T], gx: &mut [T]) {
    let (wi, wo, s) = (p.w.input, p.w.output, p.w.stride);
    let mut share = vec![T::zero(); wo];
    for oh in 0..p.h.output {
        let (hs, he) = p.h.clipped(oh);
        let rows = row_count::<T>(p, oh);
        for ((v, &g), &c) in share
            .iter_mut()
            .zip(&g[oh * wo..(oh + 1) * wo])
            .zip(columns)
        {
            *v = g / (rows * c);
        }
        for ih in hs..he {
            let row = &mut gx[ih * wi..(ih + 1) * wi];
            for kw in 0..p.w.kernel {
                let (outs, first) = p.w.reading(kw);
                if outs.is_empty() {
                    continue;
                }
                let share = &share[outs];
                if s == 1 {
                    for (o, &v) in row[first..first + share.len()].iter_mut().zip(share) {
                        *o += v;
                    }
                } else {
                    for (o, &v) in row[first..].iter_mut().step_by(s).zip(share) {
                        *o += v;
                    }
                }
            }
        }
    }
}

/// Each output's gradient `g` added to its maximum.
pub(crate) fn max_backward(p: &Pool2d, g: &Tensor, indices: &[u32]) -> Tensor {
    let (ip, op) = (p.in_plane(), p.out_plane());
    crate::dispatch_dtype!(g.dtype(), T => {
        let g = g.as_slice::<T>();
        let gx = build_chunks(p.n * p.c * ip, ip, ip + g.len(), |i, out: &mut [T]| {
            for (&gv, &at) in g[i * op..(i + 1) * op].iter().zip(&indices[i * op..(i + 1) * op]) {
                out[at as usize] += gv;
            }
        });
        Tensor::from_vec(gx, &p.in_shape())
    })
}

/// Work of one pooling pass over `len` values: each is read about
/// kernel area / stride area times.
fn work(p: &Pool2d, len: usize) -> usize {
    len * p.h.kernel * p.w.kernel / (p.h.stride * p.w.stride).max(1)
}

/// Max pooling of `x`, and each output's maximum's index within its plane.
pub(crate) fn max_pool2d(p: &Pool2d, x: &Tensor) -> (Tensor, Vec<u32>) {
    let (ip, op) = (p.in_plane(), p.out_plane());
    let mut idx = vec![0u32; p.n * p.c * op];
    let y = crate::dispatch_dtype!(x.dtype(), T => {
        let x = x.as_slice::<T>();
        let mut y = vec![T::zero(); p.n * p.c * op];
        for_each_chunk2(&mut y, &mut idx, op, op, work(p, x.len()), |i, yp, at| {
            max_plane(p, &x[i * ip..(i + 1) * ip], yp, at)
        });
        Tensor::from_vec(y, &p.out_shape())
    });
    (y, idx)
}

/// Average pooling of `x`.
pub(crate) fn avg_pool2d(p: &Pool2d, x: &Tensor) -> Tensor {
    let (ip, op) = (p.in_plane(), p.out_plane());
    crate::dispatch_dtype!(x.dtype(), T => {
        let x = x.as_slice::<T>();
        let columns = column_counts::<T>(p);
        let y = build_chunks(p.n * p.c * op, op, work(p, x.len()), |i, out: &mut [T]| {
            avg_plane(p, &columns, &x[i * ip..(i + 1) * ip], out)
        });
        Tensor::from_vec(y, &p.out_shape())
    })
}

/// The gradient of `avg_pool2d` given the output gradient `g`.
pub(crate) fn avg_pool2d_backward(p: &Pool2d, g: &Tensor) -> Tensor {
    let (ip, op) = (p.in_plane(), p.out_plane());
    crate::dispatch_dtype!(g.dtype(), T => {
        let g = g.as_slice::<T>();
        let len = p.n * p.c * ip;
        let columns = column_counts::<T>(p);
        let gx = build_chunks(len, ip, work(p, len), |i, out: &mut [T]| {
            avg_plane_backward(p, &columns, &g[i * op..(i + 1) * op], out)
        });
        Tensor::from_vec(gx, &p.in_shape())
    })
}

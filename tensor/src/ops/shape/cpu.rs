//! Shape operations on the host: copies into new row-major buffers.

use crate::cpu::par::for_each_chunk;
use crate::descriptors::PadMode;
use crate::dtype::Element;
use crate::shape::strides;

pub(crate) fn permute_kernel<T: Element>(x: &[T], shape: &[usize], perm: &[usize]) -> Vec<T> {
    let nd = shape.len();
    let in_strides = strides(shape);
    let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
    let src_strides: Vec<usize> = perm.iter().map(|&p| in_strides[p]).collect();
    let n = x.len();
    let mut out = vec![T::zero(); n];
    if n == 0 {
        return out;
    }
    let last = out_shape[nd - 1];
    let ls = src_strides[nd - 1];
    let row = |r: usize, o: &mut [T]| {
        let (mut off, mut rem) = (0, r);
        for d in (0..nd - 1).rev() {
            off += (rem % out_shape[d]) * src_strides[d];
            rem /= out_shape[d];
        }
        for (j, o) in o.iter_mut().enumerate() {
            *o = x[off + j * ls];
        }
    };
    for_each_chunk(&mut out, last, n, row);
    out
}

/// For each output position along one dim of a padded tensor, the source
/// index, or None for a zero.
fn pad_source(i: usize, before: usize, size: usize, mode: PadMode) -> Option<usize> {
    let j = i as isize - before as isize;
    if j >= 0 && (j as usize) < size {
        Some(j as usize)
    } else {
        match mode {
            PadMode::Zeros => None,
            PadMode::Replicate => Some(j.clamp(0, size as isize - 1) as usize),
        }
    }
}

pub(crate) fn pad_kernel<T: Element>(
    x: &[T],
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> Vec<T> {
    let out_shape: Vec<usize> = shape
        .iter()
        .zip(pads)
        .map(|(&s, &(a, b))| s + a + b)
        .collect();
    let n: usize = out_shape.iter().product();
    let mut out = vec![T::zero(); n];
    if n == 0 || x.is_empty() {
        return out;
    }
    let nd = shape.len();
    let st = strides(shape);
    let last = out_shape[nd - 1];
    let row = |r: usize, o: &mut [T]| {
        let (mut off, mut rem) = (0, r);
        for d in (0..nd - 1).rev() {
            let i = rem % out_shape[d];
            rem /= out_shape[d];
            match pad_source(i, pads[d].0, shape[d], mode) {
                Some(j) => off += j * st[d],
                None => return,
            }
        }
        // The last dim: the source row copied whole between its pads (zeros
        // already, or the edge values repeated).
        let (before, size) = (pads[nd - 1].0, shape[nd - 1]);
        let src = &x[off..off + size];
        let (head, rest) = o.split_at_mut(before);
        let (middle, tail) = rest.split_at_mut(size);
        middle.copy_from_slice(src);
        if mode == PadMode::Replicate {
            head.fill(src[0]);
            tail.fill(src[size - 1]);
        }
    };
    for_each_chunk(&mut out, last, n, row);
    out
}

/// The gradient of `pad`: each output gradient added back to its source.
pub(crate) fn pad_backward_kernel<T: Element>(
    g: &[T],
    shape: &[usize],
    pads: &[(usize, usize)],
    mode: PadMode,
) -> Vec<T> {
    let out_shape: Vec<usize> = shape
        .iter()
        .zip(pads)
        .map(|(&s, &(a, b))| s + a + b)
        .collect();
    let mut dx = vec![T::zero(); shape.iter().product()];
    if dx.is_empty() {
        return dx;
    }
    let nd = shape.len();
    let st = strides(shape);
    let mut idx = vec![0usize; nd];
    for &gv in g {
        let mut off = Some(0);
        for d in 0..nd {
            off = match (off, pad_source(idx[d], pads[d].0, shape[d], mode)) {
                (Some(o), Some(j)) => Some(o + j * st[d]),
                _ => None,
            };
        }
        if let Some(o) = off {
            dx[o] += gv;
        }
        for d in (0..nd).rev() {
            idx[d] += 1;
            if idx[d] < out_shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    dx
}

/// `len` entries from `start` of the middle axis of an `outer × size ×
/// inner` buffer.
pub(crate) fn narrow<T: Element>(
    x: &[T],
    (outer, size, inner): (usize, usize, usize),
    start: usize,
    len: usize,
) -> Vec<T> {
    let mut out = Vec::with_capacity(outer * len * inner);
    for o in 0..outer {
        let base = (o * size + start) * inner;
        out.extend_from_slice(&x[base..base + len * inner]);
    }
    out
}

/// The entries of the middle axis at `indices`, in that order.
pub(crate) fn index_select<T: Element>(
    x: &[T],
    (outer, size, inner): (usize, usize, usize),
    indices: &[usize],
) -> Vec<T> {
    let mut out = Vec::with_capacity(outer * indices.len() * inner);
    for o in 0..outer {
        for &i in indices {
            let base = (o * size + i) * inner;
            out.extend_from_slice(&x[base..base + inner]);
        }
    }
    out
}

/// Rows of `g` added into `size` zero rows of the middle axis at `indices`.
pub(crate) fn index_add<T: Element>(
    g: &[T],
    (outer, size, inner): (usize, usize, usize),
    indices: &[usize],
) -> Vec<T> {
    let mut out = vec![T::default(); outer * size * inner];
    for o in 0..outer {
        for (k, &i) in indices.iter().enumerate() {
            let src = &g[(o * indices.len() + k) * inner..][..inner];
            let dst = &mut out[(o * size + i) * inner..][..inner];
            dst.iter_mut().zip(src).for_each(|(a, &b)| *a += b);
        }
    }
    out
}

/// `outer` blocks, each the concatenation of every part's block (`parts`
/// are the buffers and their block lengths).
pub(crate) fn cat<T: Element>(parts: &[(&[T], usize)], outer: usize) -> Vec<T> {
    let total: usize = parts.iter().map(|&(_, w)| w).sum();
    let mut out = Vec::with_capacity(outer * total);
    for o in 0..outer {
        for &(x, w) in parts {
            out.extend_from_slice(&x[o * w..(o + 1) * w]);
        }
    }
    out
}

/// `x` of `shape` reversed along the axes where `fl` is set.
pub(crate) fn flip<T: Element>(x: &[T], shape: &[usize], fl: &[bool]) -> Vec<T> {
    let nd = shape.len();
    let st = strides(shape);
    let n = x.len();
    let mut out = vec![T::default(); n];
    if n > 0 {
        let last = shape[nd - 1];
        out.chunks_mut(last).enumerate().for_each(|(r, o)| {
            let (mut off, mut rem) = (0, r);
            for d in (0..nd - 1).rev() {
                let i = rem % shape[d];
                rem /= shape[d];
                off += if fl[d] { shape[d] - 1 - i } else { i } * st[d];
            }
            for (j, o) in o.iter_mut().enumerate() {
                *o = x[off + if fl[nd - 1] { last - 1 - j } else { j }];
            }
        });
    }
    out
}

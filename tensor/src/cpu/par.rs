//! Parallel loops over independent, equally sized chunks of an output
//! buffer: split across rayon's threads when the work is large enough to
//! pay for it, sequential otherwise.
//!
//! `build_chunks` and `build_channels` also allocate the output: each chunk
//! is zeroed by the thread that then fills it, right before, so there is
//! no serial pass over the whole buffer and the chunk is in cache.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::dtype::Element;

/// Element count above which loops are split across rayon's threads.
pub(crate) const PAR_THRESHOLD: usize = 1 << 15;
/// Elements per parallel chunk of the element-wise maps.
pub(crate) const PAR_CHUNK: usize = 1 << 14;

/// Fewest elements one parallel task should cover.
const MIN_TASK: usize = 4096;

/// Call `f(i, chunk)` for the `i`-th `chunk_len`-sized chunk of `out`.
/// `work` is the number of elements the whole loop touches.
pub(crate) fn for_each_chunk<T, F>(out: &mut [T], chunk_len: usize, work: usize, f: F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync + Send,
{
    if chunk_len == 0 || out.is_empty() {
        return;
    }
    if work >= PAR_THRESHOLD && out.len() > chunk_len {
        let per_task = (MIN_TASK / chunk_len).max(1);
        out.par_chunks_mut(chunk_len)
            .with_min_len(per_task)
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    } else {
        out.chunks_mut(chunk_len)
            .enumerate()
            .for_each(|(i, c)| f(i, c));
    }
}

/// Like `for_each_chunk` over two buffers cut into the same number of
/// chunks: `f(i, chunk_a, chunk_b)`.
pub(crate) fn for_each_chunk2<A, B, F>(
    a: &mut [A],
    b: &mut [B],
    len_a: usize,
    len_b: usize,
    work: usize,
    f: F,
) where
    A: Send,
    B: Send,
    F: Fn(usize, &mut [A], &mut [B]) + Sync + Send,
{
    if len_a == 0 || len_b == 0 || a.is_empty() {
        return;
    }
    if work >= PAR_THRESHOLD && a.len() > len_a {
        let per_task = (MIN_TASK / len_a).max(1);
        a.par_chunks_mut(len_a)
            .zip(b.par_chunks_mut(len_b))
            .with_min_len(per_task)
            .enumerate()
            .for_each(|(i, (x, y))| f(i, x, y));
    } else {
        a.chunks_mut(len_a)
            .zip(b.chunks_mut(len_b))
            .enumerate()
            .for_each(|(i, (x, y))| f(i, x, y));
    }
}

/// Zero a chunk of fresh memory and view it as initialised.
fn zero_init<T: Element>(c: &mut [MaybeUninit<T>]) -> &mut [T] {
    c.fill(MaybeUninit::new(T::zero()));
    // SAFETY: every element was initialised just above, and
    // `MaybeUninit<T>` has the layout of `T`.
    unsafe { &mut *(c as *mut [MaybeUninit<T>] as *mut [T]) }
}

/// A new vector of `len` values: `f(i, chunk)` fills the `i`-th
/// `chunk_len`-sized chunk, zeroed beforehand (as `for_each_chunk`).
pub(crate) fn build_chunks<T, F>(len: usize, chunk_len: usize, work: usize, f: F) -> Vec<T>
where
    T: Element,
    F: Fn(usize, &mut [T]) + Sync + Send,
{
    if chunk_len == 0 {
        assert_eq!(len, 0, "build_chunks: empty chunks of a non-empty buffer");
        return Vec::new();
    }
    let mut v: Vec<T> = Vec::with_capacity(len);
    for_each_chunk(
        &mut v.spare_capacity_mut()[..len],
        chunk_len,
        work,
        |i, c| f(i, zero_init(c)),
    );
    // SAFETY: the chunks cover all `len` slots and `zero_init` initialised
    // each one (a panic in `f` propagates before this line).
    unsafe { v.set_len(len) };
    v
}

/// A new `N×C×S` buffer built channel by channel: `f(ch, planes)` fills
/// channel `ch`'s N planes (batch order, zeroed beforehand) and returns a
/// result; results in channel order. In parallel over channels when
/// `work` is large enough.
pub(crate) fn build_channels<T, R, F>(
    n: usize,
    c: usize,
    s: usize,
    work: usize,
    f: F,
) -> (Vec<T>, Vec<R>)
where
    T: Element,
    R: Send,
    F: Fn(usize, &mut [&mut [T]]) -> R + Sync + Send,
{
    let len = n * c * s;
    let mut v: Vec<T> = Vec::with_capacity(len);
    let results = {
        let mut groups: Vec<Vec<&mut [MaybeUninit<T>]>> =
            (0..c).map(|_| Vec::with_capacity(n)).collect();
        if s > 0 {
            for (p, plane) in v.spare_capacity_mut()[..len].chunks_mut(s).enumerate() {
                groups[p % c].push(plane);
            }
        }
        let run = |(ch, g): (usize, Vec<&mut [MaybeUninit<T>]>)| {
            let mut planes: Vec<&mut [T]> = g.into_iter().map(zero_init).collect();
            f(ch, &mut planes)
        };
        if work >= PAR_THRESHOLD && c > 1 {
            groups.into_par_iter().enumerate().map(run).collect()
        } else {
            groups.into_iter().enumerate().map(run).collect()
        }
    };
    // SAFETY: the planes cover all `len` slots (len = 0 when s = 0) and
    // `zero_init` initialised each one.
    unsafe { v.set_len(len) };
    (v, results)
}

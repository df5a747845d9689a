//! Parallel loops over independent, equally sized chunks of an output
//! buffer: split across rayon's threads when the work is large enough to
//! pay for it, sequential otherwise.

use rayon::prelude::*;

use crate::ops::elementwise::PAR_THRESHOLD;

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

/// `f(i)` for every `i < n`, collected in order; in parallel when `work`
/// (elements touched in all) is large enough.
pub(crate) fn map_range<R, F>(n: usize, work: usize, f: F) -> Vec<R>
where
    R: Send,
    F: Fn(usize) -> R + Sync + Send,
{
    if work >= PAR_THRESHOLD && n > 1 {
        (0..n).into_par_iter().map(f).collect()
    } else {
        (0..n).map(f).collect()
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

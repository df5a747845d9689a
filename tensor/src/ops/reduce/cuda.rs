//! Reductions on the GPU: sum, mean, max and min over any set of
//! dimensions (so also `sum_to_shape`), and argmax.
//!
//! The shape is first simplified: size-1 dimensions dropped, neighbouring
//! dimensions that are both reduced or both kept merged. What is left is
//! an alternation of kept and reduced groups, e.g. N×C×H×W → 1×C×1×1 is
//! [N: reduced, C: kept, H·W: reduced]. Then one pass per reduced group,
//! innermost first, each over a [outer, len, inner] view: a warp or block
//! per output when inner == 1, a thread per output (coalesced over inner)
//! otherwise. A pass with few outputs and a long `len` cuts `len` into
//! chunks and writes partials, which the next pass combines (two-stage
//! reductions of big tensors to a scalar). Intermediate passes keep f64
//! partials; the chunking depends on the shape only, so results do not
//! vary between runs.

use cudarc::driver::LaunchConfig;

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};
use crate::descriptors::ReduceOp;
use crate::dtype::DType;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "reduce",
    code: include_str!("reduce.cu"),
};

/// Threads per block of the row kernels.
const BLOCK: u32 = 256;

/// Rows at least this long get a block each, shorter ones a warp;
/// rows of at most `SHORT_ROW` go to the thread-per-output kernel.
const BLOCK_ROW: usize = 1024;
const SHORT_ROW: usize = 32;

/// A group of merged dimensions: its element count and whether it is reduced.
#[derive(Copy, Clone, Debug, PartialEq)]
struct Group {
    size: usize,
    reduced: bool,
}

/// Drop size-1 dimensions and merge neighbours of the same kind.
fn groups(shape: &[usize], dims: &[usize]) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    for (d, &size) in shape.iter().enumerate() {
        if size == 1 {
            continue;
        }
        let reduced = dims.contains(&d);
        match out.last_mut() {
            Some(g) if g.reduced == reduced => g.size *= size,
            _ => out.push(Group { size, reduced }),
        }
    }
    out
}

/// How one pass over [outer, len, inner] runs: the kernel and the number
/// of chunks `len` is cut into.
#[derive(Copy, Clone, Debug, PartialEq)]
enum Kernel {
    RowsBlock,
    RowsWarp,
    Cols,
}

fn plan(outer: usize, len: usize, inner: usize) -> (Kernel, usize) {
    let split = |target_tasks: usize, tasks: usize, min_chunk: usize| -> usize {
        if tasks >= target_tasks {
            1
        } else {
            len.div_ceil(min_chunk)
                .min(target_tasks.div_ceil(tasks))
                .max(1)
        }
    };
    if inner == 1 && len > SHORT_ROW {
        if len >= BLOCK_ROW {
            (Kernel::RowsBlock, split(1024, outer, 4096))
        } else {
            (Kernel::RowsWarp, 1)
        }
    } else {
        (Kernel::Cols, split(1 << 16, outer * inner, 32))
    }
}

fn code(op: ReduceOp) -> i32 {
    match op {
        ReduceOp::Sum | ReduceOp::Mean => 0,
        ReduceOp::Max => 2,
        ReduceOp::Min => 3,
    }
}

/// `op` over the (sorted, distinct) `dims` of `x` of shape `shape`; the
/// result holds the kept dimensions' elements in order.
pub(crate) fn reduce(
    x: &CudaStorage,
    shape: &[usize],
    dims: &[usize],
    op: ReduceOp,
) -> CudaStorage {
    let dev = x.device();
    let dtype = x.dtype();
    let r_total: usize = dims.iter().map(|&d| shape[d]).product();
    let n_out: usize = shape
        .iter()
        .enumerate()
        .filter(|(d, _)| !dims.contains(d))
        .map(|(_, &s)| s)
        .product();
    assert!(
        r_total > 0 || matches!(op, ReduceOp::Sum | ReduceOp::Mean),
        "{op:?}: cannot reduce over an empty dimension"
    );
    if n_out == 0 {
        return CudaStorage::alloc(dev, dtype, 0);
    }
    if r_total == 0 {
        let fill = if op == ReduceOp::Mean { f64::NAN } else { 0.0 };
        return crate::ops::elementwise::cuda::full(dev, dtype, n_out, fill);
    }
    let mut gs = groups(shape, dims);
    if !gs.iter().any(|g| g.reduced) {
        // Only size-1 dimensions are reduced: the values stay as they are.
        return x.duplicate();
    }
    let scale = if op == ReduceOp::Mean {
        1.0 / r_total as f64
    } else {
        1.0
    };
    // The buffer being reduced; `None` while it is still `x`.
    let mut cur: Option<CudaStorage> = None;
    let mut cur_acc = false;
    loop {
        let g = gs.iter().rposition(|g| g.reduced).expect("a reduced group");
        let outer: usize = gs[..g].iter().map(|g| g.size).product();
        let inner: usize = gs[g + 1..].iter().map(|g| g.size).product();
        let len = gs[g].size;
        let (kernel, splits) = plan(outer, len, inner);
        let chunk = len.div_ceil(splits);
        let splits = len.div_ceil(chunk);
        let last = splits == 1 && gs[..g].iter().all(|g| !g.reduced);
        let n = outer * splits * inner;
        let y = CudaStorage::alloc(dev, if last { dtype } else { DType::F64 }, n);
        let input = cur.as_ref().unwrap_or(x);
        let suffix = match (cur_acc, !last) {
            (false, false) => "tt",
            (false, true) => "ta",
            (true, false) => "at",
            (true, true) => "aa",
        };
        let pass_scale = if last { scale } else { 1.0 };
        let name = match kernel {
            Kernel::RowsBlock => "rows_block",
            Kernel::RowsWarp => "rows_warp",
            Kernel::Cols => "cols",
        };
        let launch = Launch::new(dev, &SOURCE, dtype, &format!("{name}_{suffix}"))
            .buf(input)
            .buf(&y);
        match kernel {
            Kernel::RowsBlock | Kernel::RowsWarp => {
                let tasks = outer * splits;
                let per_block = if kernel == Kernel::RowsBlock {
                    1
                } else {
                    (BLOCK / 32) as usize
                };
                let blocks = tasks.div_ceil(per_block).clamp(1, 1 << 20) as u32;
                launch
                    .int(len as i64)
                    .int(splits as i64)
                    .int(chunk as i64)
                    .int(tasks as i64)
                    .i32(code(op))
                    .pod(&pass_scale)
                    .run(LaunchConfig {
                        grid_dim: (blocks, 1, 1),
                        block_dim: (BLOCK, 1, 1),
                        shared_mem_bytes: 0,
                    });
            }
            Kernel::Cols => launch
                .int(outer as i64)
                .int(len as i64)
                .int(inner as i64)
                .int(splits as i64)
                .int(chunk as i64)
                .i32(code(op))
                .pod(&pass_scale)
                .run(grid_1d(n)),
        }
        if last {
            return y;
        }
        cur = Some(y);
        cur_acc = true;
        if splits > 1 {
            gs[g].size = splits;
        } else {
            gs.remove(g);
            // The kept groups either side now touch: merge them.
            if g > 0 && g < gs.len() && !gs[g - 1].reduced && !gs[g].reduced {
                gs[g - 1].size *= gs[g].size;
                gs.remove(g);
            }
        }
    }
}

/// Index of the first largest value along `len` of `x` viewed as
/// [outer, len, inner] (first NaN if any), as values of `x`'s type.
pub(crate) fn argmax(x: &CudaStorage, outer: usize, len: usize, inner: usize) -> CudaStorage {
    let dev = x.device();
    let n = outer * inner;
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    if inner == 1 && len > SHORT_ROW {
        let per_block = (BLOCK / 32) as usize;
        Launch::new(dev, &SOURCE, x.dtype(), "argmax_rows")
            .buf(x)
            .buf(&y)
            .int(outer as i64)
            .int(len as i64)
            .run(LaunchConfig {
                grid_dim: (n.div_ceil(per_block).clamp(1, 1 << 20) as u32, 1, 1),
                block_dim: (BLOCK, 1, 1),
                shared_mem_bytes: 0,
            });
    } else {
        Launch::new(dev, &SOURCE, x.dtype(), "argmax_cols")
            .buf(x)
            .buf(&y)
            .int(outer as i64)
            .int(len as i64)
            .int(inner as i64)
            .run(grid_1d(n));
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_drop_ones_and_merge_neighbours() {
        let g = |size, reduced| Group { size, reduced };
        // N×C×H×W → 1×C×1×1
        assert_eq!(
            groups(&[2, 3, 4, 5], &[0, 2, 3]),
            vec![g(2, true), g(3, false), g(20, true)]
        );
        // batch of one: only C and H·W remain
        assert_eq!(
            groups(&[1, 3, 4, 5], &[0, 2, 3]),
            vec![g(3, false), g(20, true)]
        );
        assert_eq!(groups(&[6, 1, 7], &[1]), vec![g(42, false)]);
    }

    #[test]
    fn plans_split_long_reductions_with_few_outputs() {
        // A sum of 10M values to a scalar: many block partials first.
        let (k, s) = plan(1, 10_000_000, 1);
        assert_eq!(k, Kernel::RowsBlock);
        assert!(s >= 512, "{s}");
        // ... which the second pass combines in one go.
        assert_eq!(plan(1, s, 1).1, 1);
        // Many outputs: no split.
        assert_eq!(plan(4096, 5000, 1), (Kernel::RowsBlock, 1));
        assert_eq!(plan(1000, 100, 1), (Kernel::RowsWarp, 1));
        assert_eq!(plan(10, 8, 1), (Kernel::Cols, 1));
        // Leading dims of a big tensor reduced to a short vector.
        let (k, s) = plan(1, 100_000, 16);
        assert_eq!(k, Kernel::Cols);
        assert!(s > 1);
    }
}

//! vol2col and col2vol over one tile of output positions, for 2 or 3
//! spatial axes alike (2-D geometries have a unit depth axis).
//!
//! A tile's column matrix has one row per (input channel, kernel offset)
//! and one column per output position of the tile, row-major, so GEMM reads
//! contiguous panels and stride-1 rows are plain copies of input rows.

use crate::descriptors::Geometry;
use crate::dtype::Element;

/// The part of one output row (fixed output depth and height) inside a
/// tile, for one kernel offset.
#[derive(Copy, Clone, Debug)]
struct Run {
    /// First column of the run within the tile.
    col: usize,
    len: usize,
    /// Columns `lo..hi` of the run read the input; the others are padding.
    lo: usize,
    hi: usize,
    /// Offset within one input channel read by column `lo`.
    src: usize,
}

/// Where every column of a tile reads the input, computed once per tile
/// and shared by all channels.
#[derive(Default)]
pub(crate) struct TilePlan {
    /// `k_vol × rows` runs, kernel offset major.
    runs: Vec<Run>,
    rows: usize,
    k_vol: usize,
    len: usize,
    in_vol: usize,
    stride_w: usize,
}

/// Output positions `o` of an axis (size `out`) whose input coordinate
/// `o·stride + offset` lies in `0..size`, as a range.
fn valid(out: usize, size: usize, stride: usize, offset: isize) -> (usize, usize) {
    let lo = if offset >= 0 {
        0
    } else {
        (-offset as usize).div_ceil(stride)
    };
    let last = size as isize - 1 - offset;
    let hi = if last < 0 {
        0
    } else {
        last as usize / stride + 1
    };
    (lo.min(out), hi.min(out))
}

impl TilePlan {
    /// Plan the tile of output positions `p0..p1` (flattened over the
    /// output volume), reusing this plan's buffer.
    pub fn plan(&mut self, g: &Geometry, p0: usize, p1: usize) {
        let [_, oh, ow] = g.output;
        let [_, ih, iw] = g.input;
        let [kd, kh, kw] = g.kernel;
        // Output rows (fixed depth and height) the tile touches.
        let mut rows = Vec::new();
        let mut p = p0;
        while p < p1 {
            let (row, ox) = (p / ow, p % ow);
            let end = (p - ox + ow).min(p1);
            rows.push((row / oh, row % oh, ox, end - p, p - p0));
            p = end;
        }
        self.runs.clear();
        for kz in 0..kd {
            for ky in 0..kh {
                for kx in 0..kw {
                    let off =
                        |a: usize, k: usize| (k * g.dilation[a]) as isize - g.padding[a] as isize;
                    let (oz_lo, oz_hi) = valid(g.output[0], g.input[0], g.stride[0], off(0, kz));
                    let (oy_lo, oy_hi) = valid(oh, ih, g.stride[1], off(1, ky));
                    let (ox_lo, ox_hi) = valid(ow, iw, g.stride[2], off(2, kx));
                    for &(oz, oy, ox0, len, col) in &rows {
                        let inside = (oz_lo..oz_hi).contains(&oz) && (oy_lo..oy_hi).contains(&oy);
                        let (lo, hi) = if inside {
                            let lo = ox_lo.clamp(ox0, ox0 + len);
                            (lo, ox_hi.clamp(lo, ox0 + len))
                        } else {
                            (ox0, ox0)
                        };
                        let src = if hi > lo {
                            let iz = (oz * g.stride[0]) as isize + off(0, kz);
                            let iy = (oy * g.stride[1]) as isize + off(1, ky);
                            let ix = (lo * g.stride[2]) as isize + off(2, kx);
                            ((iz as usize * ih) + iy as usize) * iw + ix as usize
                        } else {
                            0
                        };
                        self.runs.push(Run {
                            col,
                            len,
                            lo: lo - ox0,
                            hi: hi - ox0,
                            src,
                        });
                    }
                }
            }
        }
        self.rows = rows.len();
        self.k_vol = g.k_vol();
        self.len = p1 - p0;
        self.in_vol = g.in_vol();
        self.stride_w = g.stride[2];
    }

    /// Fill `col` (`channels·k_vol × len`, row-major) from the channels of
    /// `x` (`channels × in_vol`). Every value is written, padding as zero.
    pub fn vol2col<T: Element>(&self, x: &[T], col: &mut [T]) {
        let channels = x.len() / self.in_vol;
        debug_assert_eq!(col.len(), channels * self.k_vol * self.len);
        let sw = self.stride_w;
        for (c, xc) in x.chunks_exact(self.in_vol).enumerate() {
            for k in 0..self.k_vol {
                let row = &mut col[(c * self.k_vol + k) * self.len..][..self.len];
                for r in &self.runs[k * self.rows..(k + 1) * self.rows] {
                    let seg = &mut row[r.col..r.col + r.len];
                    let (head, rest) = seg.split_at_mut(r.lo);
                    let (body, tail) = rest.split_at_mut(r.hi - r.lo);
                    // Most runs have no padding: skip the empty fills.
                    if !head.is_empty() {
                        head.fill(T::zero());
                    }
                    let src = &xc[r.src..];
                    match sw {
                        1 => body.copy_from_slice(&src[..body.len()]),
                        // Fixed-stride chunks vectorise; a runtime step does not.
                        2 => {
                            for (v, s) in body.iter_mut().zip(src.chunks(2)) {
                                *v = s[0];
                            }
                        }
                        _ => {
                            for (v, &s) in body.iter_mut().zip(src.iter().step_by(sw)) {
                                *v = s;
                            }
                        }
                    }
                    if !tail.is_empty() {
                        tail.fill(T::zero());
                    }
                }
            }
        }
    }

    /// Add `col` (`channels·k_vol × len`) back to where `vol2col` read it,
    /// into the channels of `dx` (`channels × in_vol`).
    pub fn col2vol<T: Element>(&self, col: &[T], dx: &mut [T]) {
        let channels = dx.len() / self.in_vol;
        debug_assert_eq!(col.len(), channels * self.k_vol * self.len);
        let sw = self.stride_w;
        for (c, dc) in dx.chunks_exact_mut(self.in_vol).enumerate() {
            for k in 0..self.k_vol {
                let row = &col[(c * self.k_vol + k) * self.len..][..self.len];
                for r in &self.runs[k * self.rows..(k + 1) * self.rows] {
                    let seg = &row[r.col + r.lo..r.col + r.hi];
                    let dst = &mut dc[r.src..];
                    match sw {
                        1 => {
                            for (d, &v) in dst.iter_mut().zip(seg) {
                                *d += v;
                            }
                        }
                        2 => {
                            for (d, &v) in dst.chunks_mut(2).zip(seg) {
                                d[0] += v;
                            }
                        }
                        _ => {
                            for (d, &v) in dst.iter_mut().step_by(sw).zip(seg) {
                                *d += v;
                            }
                        }
                    }
                }
            }
        }
    }
}

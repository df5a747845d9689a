//! The input gradient of a stride-1 convolution as a forward convolution:
//! `dx = gy ⋆ W'`, where `W'[ci][co][k] = W[co][ci][K − 1 − k]` (the kernel
//! flipped on every axis, input and output channels swapped) and each
//! axis is padded by `d·(k − 1) − p`. Its columns hold `c_out·k_vol` rows
//! gathered by vol2col and feed one GEMM with a long inner dimension,
//! where the column-gradient route (`Wᵀ · gy`, inner dimension `c_out`,
//! then col2vol's scattered adds) writes and re-reads `c_in·k_vol` rows.

use crate::descriptors::Geometry;
use crate::dtype::Element;

/// The forward geometry whose output is the input gradient of `g`, where
/// that exists: stride 1 on every axis, a kernel wider than one value, and
/// padding at most `d·(k − 1)` (so the adjoint's padding is not negative),
/// and output channels to sum over.
pub(crate) fn adjoint(g: &Geometry) -> Option<Geometry> {
    if g.stride != [1; 3] || g.pointwise() || g.c_out == 0 {
        return None;
    }
    let mut padding = [0; 3];
    for (a, pad) in padding.iter_mut().enumerate() {
        let reach = g.dilation[a] * (g.kernel[a] - 1);
        // The adjoint pads by reach − p on both sides: it must be a valid
        // padding, and the output (in + 2p − reach) must not be empty.
        if g.padding[a] > reach || g.output[a] == 0 {
            return None;
        }
        *pad = reach - g.padding[a];
    }
    Some(Geometry {
        batch: g.batch,
        c_in: g.c_out,
        c_out: g.c_in,
        input: g.output,
        kernel: g.kernel,
        output: g.input,
        stride: [1; 3],
        padding,
        dilation: g.dilation,
    })
}

/// `W'` of `w` (`c_out × c_in × k_vol`): `c_in × c_out × k_vol`, each
/// kernel reversed (reversing the flattened offsets flips every axis).
pub(crate) fn flip_weight<T: Element>(w: &[T], c_out: usize, c_in: usize, k_vol: usize) -> Vec<T> {
    let mut f = Vec::with_capacity(w.len());
    for ci in 0..c_in {
        for co in 0..c_out {
            let k = &w[(co * c_in + ci) * k_vol..][..k_vol];
            f.extend(k.iter().rev());
        }
    }
    f
}

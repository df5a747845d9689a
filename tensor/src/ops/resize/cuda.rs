//! Bilinear and trilinear resizing on the GPU (kernels in
//! `resize.cu`).

use crate::cuda::{grid_1d, CudaStorage, KernelSource, Launch};

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "resize",
    code: include_str!("resize.cu"),
};

/// Mirror of the kernels' `Resize` struct.
#[repr(C)]
#[derive(Copy, Clone, Debug)]
struct Geom {
    planes: i64,
    input: [i64; 3],
    output: [i64; 3],
    align: i32,
}

/// The geometry of resizing `input` (`N×C×…`, 2 or 3 spatial dims) to the
/// spatial size `size`; a 2-D resize is a 3-D one with depth 1.
fn geom(input: &[usize], size: &[usize], align_corners: bool) -> Geom {
    let pad = |s: &[usize]| -> [i64; 3] {
        let mut v = [1i64; 3];
        for (d, &n) in s.iter().rev().enumerate() {
            v[2 - d] = n as i64;
        }
        v
    };
    assert!(size.len() <= 3, "resize: at most 3 spatial dimensions");
    Geom {
        planes: (input[0] * input[1]) as i64,
        input: pad(&input[2..]),
        output: pad(size),
        align: align_corners as i32,
    }
}

/// `x` of shape `input` resized to the spatial size `size`.
pub(crate) fn resize(
    x: &CudaStorage,
    input: &[usize],
    size: &[usize],
    align_corners: bool,
) -> CudaStorage {
    let dev = x.device();
    let n = input[0] * input[1] * size.iter().product::<usize>();
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    Launch::new(dev, &SOURCE, x.dtype(), "resize_fwd")
        .buf(x)
        .buf(&y)
        .pod(&geom(input, size, align_corners))
        .run(grid_1d(n));
    y
}

/// The gradient to an input of shape `input` from the gradient `g` of
/// its resize to the spatial size `size`.
pub(crate) fn resize_backward(
    g: &CudaStorage,
    input: &[usize],
    size: &[usize],
    align_corners: bool,
) -> CudaStorage {
    let dev = g.device();
    let n: usize = input.iter().product();
    let gx = CudaStorage::alloc(dev, g.dtype(), n);
    Launch::new(dev, &SOURCE, g.dtype(), "resize_bwd")
        .buf(g)
        .buf(&gx)
        .pod(&geom(input, size, align_corners))
        .run(grid_1d(n));
    gx
}

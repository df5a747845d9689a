//! 2-D max and average pooling on the GPU (kernels in `pool.cu`).

use std::sync::Arc;

use cudarc::driver::{CudaSlice, DevicePtr};

use crate::cuda::{grid_1d, CudaDevice, CudaStorage, KernelSource, Launch};
use crate::descriptors::Pool2d;

pub(crate) const SOURCE: KernelSource = KernelSource {
    name: "pool",
    code: include_str!("pool.cu"),
};

/// Mirror of the kernels' `Pool` struct: plane count, input and output
/// plane sizes, kernel, stride and padding (rows, then columns).
#[repr(C)]
#[derive(Copy, Clone, Debug)]
pub(crate) struct PoolGeom {
    pub planes: i64,
    pub ih: i64,
    pub iw: i64,
    pub oh: i64,
    pub ow: i64,
    pub kh: i64,
    pub kw: i64,
    pub sh: i64,
    pub sw: i64,
    pub ph: i64,
    pub pw: i64,
}

impl PoolGeom {
    fn inputs(&self) -> usize {
        (self.planes * self.ih * self.iw) as usize
    }
    fn outputs(&self) -> usize {
        (self.planes * self.oh * self.ow) as usize
    }
}

/// Per output of a max pooling, the index of its maximum in its input
/// plane, in device memory.
pub struct DeviceIndices {
    buf: CudaSlice<u32>,
    dev: Arc<CudaDevice>,
}

impl DeviceIndices {
    pub(crate) fn len(&self) -> usize {
        self.buf.len()
    }

    pub(crate) fn device(&self) -> &Arc<CudaDevice> {
        &self.dev
    }

    /// Raw address, passed to the kernels as a 64-bit word.
    fn ptr(&self) -> i64 {
        self.buf.device_ptr(self.dev.stream()).0 as i64
    }

    /// A copy on the host (waits for the queued work).
    pub(crate) fn download(&self) -> Vec<u32> {
        self.dev
            .stream()
            .clone_dtoh(&self.buf)
            .unwrap_or_else(|e| panic!("cuda:{}: copy to host: {e}", self.dev.ordinal()))
    }
}

pub(crate) fn max_pool2d(x: &CudaStorage, geom: &PoolGeom) -> (CudaStorage, DeviceIndices) {
    let dev = x.device();
    let n = geom.outputs();
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    // SAFETY: the kernel writes every index before any read.
    let buf = unsafe { dev.stream().alloc::<u32>(n) }
        .unwrap_or_else(|e| panic!("cuda:{}: allocation: {e}", dev.ordinal()));
    let idx = DeviceIndices {
        buf,
        dev: dev.clone(),
    };
    Launch::new(dev, &SOURCE, x.dtype(), "max_pool2d_fwd")
        .buf(x)
        .buf(&y)
        .int(idx.ptr())
        .pod(geom)
        .run(grid_1d(n));
    (y, idx)
}

pub(crate) fn max_pool2d_backward(
    g: &CudaStorage,
    idx: &DeviceIndices,
    geom: &PoolGeom,
) -> CudaStorage {
    let dev = g.device();
    let n = geom.inputs();
    let gx = CudaStorage::alloc(dev, g.dtype(), n);
    Launch::new(dev, &SOURCE, g.dtype(), "max_pool2d_bwd")
        .buf(g)
        .int(idx.ptr())
        .buf(&gx)
        .pod(geom)
        .run(grid_1d(n));
    gx
}

pub(crate) fn avg_pool2d(x: &CudaStorage, geom: &PoolGeom) -> CudaStorage {
    let dev = x.device();
    let n = geom.outputs();
    let y = CudaStorage::alloc(dev, x.dtype(), n);
    Launch::new(dev, &SOURCE, x.dtype(), "avg_pool2d_fwd")
        .buf(x)
        .buf(&y)
        .pod(geom)
        .run(grid_1d(n));
    y
}

pub(crate) fn avg_pool2d_backward(g: &CudaStorage, geom: &PoolGeom) -> CudaStorage {
    let dev = g.device();
    let n = geom.inputs();
    let gx = CudaStorage::alloc(dev, g.dtype(), n);
    Launch::new(dev, &SOURCE, g.dtype(), "avg_pool2d_bwd")
        .buf(g)
        .buf(&gx)
        .pod(geom)
        .run(grid_1d(n));
    gx
}

/// The geometry as the GPU kernels take it.
pub(crate) fn geom(p: &Pool2d) -> PoolGeom {
    let i = |v: usize| v as i64;
    PoolGeom {
        planes: i(p.n * p.c),
        ih: i(p.h.input),
        iw: i(p.w.input),
        oh: i(p.h.output),
        ow: i(p.w.output),
        kh: i(p.h.kernel),
        kw: i(p.w.kernel),
        sh: i(p.h.stride),
        sw: i(p.w.stride),
        ph: i(p.h.pad),
        pw: i(p.w.pad),
    }
}

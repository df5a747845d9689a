//! Launching NVRTC kernels with raw arguments.

use cudarc::driver::{CudaFunction, LaunchConfig};
use cudarc::nvrtc::{CompileOptions, Ptx};

use super::device::CudaDevice;
use super::storage::CudaStorage;
use crate::dtype::DType;
use crate::error::Error;

/// CUDA C source of one op family; compiled once per element type with `T`
/// defined as `float` or `double`.
pub(crate) struct KernelSource {
    pub name: &'static str,
    pub code: &'static str,
}

/// Helpers every kernel source can use.
pub(crate) const PRELUDE: &str = r#"
typedef long long i64;
// Index of this thread in a 1-D grid, and the grid's stride.
__device__ __forceinline__ i64 thread_index() { return (i64)blockIdx.x * blockDim.x + threadIdx.x; }
__device__ __forceinline__ i64 grid_stride() { return (i64)gridDim.x * blockDim.x; }
#define FOR_EACH(i, n) for (i64 i = thread_index(); i < (n); i += grid_stride())
"#;

/// PTX for `source` with `T` as `float` or `double`, for a virtual
/// architecture such as `compute_90`.
pub(crate) fn compile(source: &KernelSource, dtype: DType, arch: &str) -> Result<Ptx, Error> {
    let ty = match dtype {
        DType::F32 => "float",
        DType::F64 => "double",
    };
    let code = format!("typedef {ty} T;\n{PRELUDE}\n{}", source.code);
    let opts = CompileOptions {
        options: vec![format!("--gpu-architecture={arch}"), "--std=c++17".into()],
        ..Default::default()
    };
    cudarc::nvrtc::compile_ptx_with_opts(&code, opts).map_err(|e| {
        let log = match e {
            cudarc::nvrtc::CompileError::CompileError { log, .. } => {
                log.to_string_lossy().into_owned()
            }
            other => format!("{other:?}"),
        };
        Error::Compile {
            source_name: source.name,
            dtype,
            log,
        }
    })
}

/// Threads per block of the 1-D element-wise launches.
pub(crate) const BLOCK: u32 = 256;

/// A 1-D launch covering `n` elements with a grid-stride loop.
pub(crate) fn grid_1d(n: usize) -> LaunchConfig {
    let blocks = n.div_ceil(BLOCK as usize).clamp(1, 1 << 20) as u32;
    LaunchConfig {
        grid_dim: (blocks, 1, 1),
        block_dim: (BLOCK, 1, 1),
        shared_mem_bytes: 0,
    }
}

/// One kernel launch being assembled: arguments are kept as raw 8-byte
/// words (device pointers, 64-bit integers, floats in their own width)
/// until `run` passes their addresses to the driver.
pub(crate) struct Launch<'d> {
    dev: &'d CudaDevice,
    func: CudaFunction,
    dtype: DType,
    words: Vec<Box<[u64]>>,
}

impl<'d> Launch<'d> {
    /// Kernel `name` of `source`, compiled for `dtype`.
    pub fn new(dev: &'d CudaDevice, source: &KernelSource, dtype: DType, name: &str) -> Self {
        Launch {
            dev,
            func: dev.function(source, dtype, name),
            dtype,
            words: Vec::new(),
        }
    }

    fn push(mut self, words: Box<[u64]>) -> Self {
        self.words.push(words);
        self
    }

    /// A buffer, passed as a device pointer (`const T*` or `T*`).
    pub fn buf(self, s: &CudaStorage) -> Self {
        let p = s.device_ptr();
        self.push(Box::new([p]))
    }

    /// A 64-bit integer (`i64`).
    pub fn int(self, v: i64) -> Self {
        self.push(Box::new([v as u64]))
    }

    /// A 32-bit integer (`int`).
    pub fn i32(self, v: i32) -> Self {
        self.push(Box::new([v as u32 as u64]))
    }

    /// A floating-point value in the kernel's element type (`T`).
    pub fn scalar(self, v: f64) -> Self {
        let w = match self.dtype {
            DType::F32 => (v as f32).to_bits() as u64,
            DType::F64 => v.to_bits(),
        };
        self.push(Box::new([w]))
    }

    /// A plain-old-data struct passed by value (fixed-size index tables).
    pub fn pod<P: Copy>(self, v: &P) -> Self {
        let n = std::mem::size_of::<P>().div_ceil(8);
        let mut words = vec![0u64; n].into_boxed_slice();
        // SAFETY: `words` holds at least size_of::<P>() bytes; P is Copy.
        unsafe {
            std::ptr::copy_nonoverlapping(
                v as *const P as *const u8,
                words.as_mut_ptr() as *mut u8,
                std::mem::size_of::<P>(),
            )
        };
        self.push(words)
    }

    /// Queue the kernel on the device's stream.
    pub fn run(mut self, cfg: LaunchConfig) {
        if cfg.grid_dim.0 == 0 || cfg.grid_dim.1 == 0 || cfg.grid_dim.2 == 0 {
            return;
        }
        let mut args: Vec<*mut std::ffi::c_void> = self
            .words
            .iter_mut()
            .map(|w| w.as_mut_ptr() as *mut std::ffi::c_void)
            .collect();
        self.dev.context().bind_to_thread().expect("bind context");
        // SAFETY: the arguments match the kernel's parameters (each op's
        // wrapper and its source are written together) and every buffer
        // outlives its use: buffers are freed in stream order.
        unsafe {
            cudarc::driver::result::launch_kernel(
                self.func.cu_function(),
                cfg.grid_dim,
                cfg.block_dim,
                cfg.shared_mem_bytes,
                self.dev.stream().cu_stream(),
                &mut args,
            )
        }
        .unwrap_or_else(|e| panic!("cuda:{}: kernel launch: {e}", self.dev.ordinal()));
    }
}

//! One CUDA device: its context, stream, compiled kernels and cuBLAS handle.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use cudarc::cublas::CudaBlas;
use cudarc::driver::{sys, CudaContext, CudaFunction, CudaModule, CudaStream};

use super::launch::KernelSource;
use crate::device::MemoryStats;
use crate::dtype::DType;
use crate::error::Error;

/// A GPU opened for this process. Every tensor on it shares its one stream,
/// so kernels run in the order they were queued and no event tracking is
/// needed.
pub struct CudaDevice {
    ordinal: usize,
    ctx: Arc<CudaContext>,
    stream: Arc<CudaStream>,
    arch: String,
    modules: Mutex<HashMap<(&'static str, DType), Arc<CudaModule>>>,
    blas: OnceLock<CudaBlas>,
}

impl std::fmt::Debug for CudaDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CudaDevice(cuda:{}, {})", self.ordinal, self.arch)
    }
}

fn driver_present() -> bool {
    // SAFETY: only probes whether the shared library can be opened.
    unsafe { cudarc::driver::sys::is_culib_present() && cudarc::nvrtc::sys::is_culib_present() }
}

/// Whether a CUDA driver, NVRTC and at least one GPU are usable.
pub fn available() -> bool {
    device_count() > 0
}

/// The number of GPUs the driver reports (0 without a driver).
pub fn device_count() -> usize {
    if !driver_present() {
        return 0;
    }
    CudaContext::device_count()
        .map(|n| n.max(0) as usize)
        .unwrap_or(0)
}

static DEVICES: OnceLock<Mutex<HashMap<usize, Arc<CudaDevice>>>> = OnceLock::new();

impl CudaDevice {
    /// The device with this ordinal, opened on first use.
    pub fn get(ordinal: usize) -> Result<Arc<CudaDevice>, Error> {
        let mut map = DEVICES
            .get_or_init(Default::default)
            .lock()
            .expect("device table lock");
        if let Some(d) = map.get(&ordinal) {
            return Ok(d.clone());
        }
        let dev = Arc::new(CudaDevice::open(ordinal)?);
        map.insert(ordinal, dev.clone());
        Ok(dev)
    }

    fn open(ordinal: usize) -> Result<CudaDevice, Error> {
        if !driver_present() {
            return Err(Error::NoDriver);
        }
        let count = device_count();
        if ordinal >= count {
            return Err(Error::NoSuchDevice { ordinal, count });
        }
        let driver = |e: &dyn std::fmt::Display| Error::Driver {
            ordinal,
            detail: e.to_string(),
        };
        let ctx = CudaContext::new(ordinal).map_err(|e| driver(&e))?;
        // One stream per device: ordering is the stream's, so the per-buffer
        // events cudarc would record on every launch are not needed.
        // SAFETY: no buffer is ever used on another stream.
        unsafe { ctx.disable_event_tracking() };
        let stream = ctx.default_stream();
        keep_freed_memory(&ctx).map_err(|e| driver(&e))?;
        let (major, minor) = ctx.compute_capability().map_err(|e| driver(&e))?;
        Ok(CudaDevice {
            ordinal,
            ctx,
            stream,
            arch: format!("compute_{major}{minor}"),
            modules: Mutex::new(HashMap::new()),
            blas: OnceLock::new(),
        })
    }

    pub fn ordinal(&self) -> usize {
        self.ordinal
    }

    pub fn stream(&self) -> &Arc<CudaStream> {
        &self.stream
    }

    pub fn context(&self) -> &Arc<CudaContext> {
        &self.ctx
    }

    /// cuBLAS bound to this device's stream, created on first use.
    pub fn blas(&self) -> &CudaBlas {
        self.blas.get_or_init(|| {
            CudaBlas::new(self.stream.clone())
                .unwrap_or_else(|e| panic!("cuda:{}: cuBLAS: {e}", self.ordinal))
        })
    }

    /// Wait for every queued kernel and copy.
    pub fn synchronize(&self) {
        self.stream
            .synchronize()
            .unwrap_or_else(|e| panic!("cuda:{}: {e}", self.ordinal));
    }

    /// The kernel `name` of `source`, compiled for `dtype` (the source sees
    /// `T` as `float` or `double`). Compiled once per process and dtype.
    pub(crate) fn function(&self, source: &KernelSource, dtype: DType, name: &str) -> CudaFunction {
        let module = {
            let mut modules = self.modules.lock().expect("module cache lock");
            modules
                .entry((source.name, dtype))
                .or_insert_with(|| self.compile(source, dtype))
                .clone()
        };
        module
            .load_function(name)
            .unwrap_or_else(|e| panic!("cuda kernel {}::{name} ({dtype}): {e}", source.name))
    }

    fn compile(&self, source: &KernelSource, dtype: DType) -> Arc<CudaModule> {
        let ptx =
            super::launch::compile(source, dtype, &self.arch).unwrap_or_else(|e| panic!("{e}"));
        self.ctx
            .load_module(ptx)
            .unwrap_or_else(|e| panic!("cuda:{}: loading `{}`: {e}", self.ordinal, source.name))
    }

    /// Bytes in use and the peak since the last reset, from the pool that
    /// every tensor allocation comes from.
    pub fn memory_stats(&self) -> MemoryStats {
        let pool = self.pool();
        let get = |attr| {
            let mut v: u64 = 0;
            // SAFETY: the attribute is a u64, written into `v`.
            unsafe {
                sys::cuMemPoolGetAttribute(pool, attr, &mut v as *mut u64 as *mut _)
                    .result()
                    .unwrap_or_else(|e| panic!("cuda:{}: pool attribute: {e}", self.ordinal));
            }
            v
        };
        MemoryStats {
            used_bytes: get(sys::CUmemPool_attribute::CU_MEMPOOL_ATTR_USED_MEM_CURRENT),
            peak_used_bytes: get(sys::CUmemPool_attribute::CU_MEMPOOL_ATTR_USED_MEM_HIGH),
            reserved_bytes: get(sys::CUmemPool_attribute::CU_MEMPOOL_ATTR_RESERVED_MEM_CURRENT),
        }
    }

    /// Start a new peak-memory measurement.
    pub fn reset_peak_memory(&self) {
        let pool = self.pool();
        let mut zero: u64 = 0;
        // SAFETY: resetting the high-water mark takes a u64 zero.
        unsafe {
            sys::cuMemPoolSetAttribute(
                pool,
                sys::CUmemPool_attribute::CU_MEMPOOL_ATTR_USED_MEM_HIGH,
                &mut zero as *mut u64 as *mut _,
            )
            .result()
            .unwrap_or_else(|e| panic!("cuda:{}: pool attribute: {e}", self.ordinal));
        }
    }

    fn pool(&self) -> sys::CUmemoryPool {
        self.ctx.bind_to_thread().expect("bind context");
        // SAFETY: the device handle is valid for the context's lifetime.
        unsafe { cudarc::driver::result::device::get_default_mem_pool(self.ctx.cu_device()) }
            .unwrap_or_else(|e| panic!("cuda:{}: memory pool: {e}", self.ordinal))
    }
}

/// Let the driver's pool keep freed blocks instead of returning them to the
/// system at each synchronisation, so steady-state training allocates
/// nothing from the driver.
fn keep_freed_memory(ctx: &Arc<CudaContext>) -> Result<(), String> {
    ctx.bind_to_thread().map_err(|e| e.to_string())?;
    // SAFETY: the attribute is a u64 threshold in bytes.
    unsafe {
        let pool = cudarc::driver::result::device::get_default_mem_pool(ctx.cu_device())
            .map_err(|e| e.to_string())?;
        let mut threshold: u64 = u64::MAX;
        sys::cuMemPoolSetAttribute(
            pool,
            sys::CUmemPool_attribute::CU_MEMPOOL_ATTR_RELEASE_THRESHOLD,
            &mut threshold as *mut u64 as *mut _,
        )
        .result()
        .map_err(|e| e.to_string())?;
    }
    Ok(())
}

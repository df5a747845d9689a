//! Tensor data in GPU memory.

use std::sync::Arc;

use cudarc::driver::{CudaSlice, DevicePtr};

use super::device::CudaDevice;
use crate::dtype::DType;
use crate::storage::CpuStorage;

/// A device buffer of one element type.
pub enum CudaBuf {
    F32(CudaSlice<f32>),
    F64(CudaSlice<f64>),
}

/// A tensor's values on a GPU.
pub struct CudaStorage {
    buf: CudaBuf,
    dev: Arc<CudaDevice>,
}

impl std::fmt::Debug for CudaStorage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "CudaStorage({}, {} elements, cuda:{})",
            self.dtype(),
            self.len(),
            self.dev.ordinal()
        )
    }
}

fn check<T>(dev: &CudaDevice, r: Result<T, cudarc::driver::DriverError>, what: &str) -> T {
    r.unwrap_or_else(|e| panic!("cuda:{}: {what}: {e}", dev.ordinal()))
}

impl CudaStorage {
    /// Uninitialised memory for `len` elements; every kernel that creates an
    /// output writes all of it.
    pub fn alloc(dev: &Arc<CudaDevice>, dtype: DType, len: usize) -> CudaStorage {
        let s = dev.stream();
        // SAFETY: the caller's kernel initialises every element before any read.
        let buf = unsafe {
            match dtype {
                DType::F32 => CudaBuf::F32(check(dev, s.alloc::<f32>(len), "allocation")),
                DType::F64 => CudaBuf::F64(check(dev, s.alloc::<f64>(len), "allocation")),
            }
        };
        CudaStorage {
            buf,
            dev: dev.clone(),
        }
    }

    /// `len` zeros.
    pub fn zeros(dev: &Arc<CudaDevice>, dtype: DType, len: usize) -> CudaStorage {
        let s = dev.stream();
        let buf = match dtype {
            DType::F32 => CudaBuf::F32(check(dev, s.alloc_zeros::<f32>(len), "allocation")),
            DType::F64 => CudaBuf::F64(check(dev, s.alloc_zeros::<f64>(len), "allocation")),
        };
        CudaStorage {
            buf,
            dev: dev.clone(),
        }
    }

    /// Copy host values to the device (queued; the host buffer is staged).
    pub fn upload(dev: &Arc<CudaDevice>, host: &CpuStorage) -> CudaStorage {
        let s = dev.stream();
        let buf = match host {
            CpuStorage::F32(v) => CudaBuf::F32(check(dev, s.clone_htod(v), "copy to device")),
            CpuStorage::F64(v) => CudaBuf::F64(check(dev, s.clone_htod(v), "copy to device")),
        };
        CudaStorage {
            buf,
            dev: dev.clone(),
        }
    }

    /// Copy the values to the host, waiting for the queued work.
    pub fn download(&self) -> CpuStorage {
        let s = self.dev.stream();
        match &self.buf {
            CudaBuf::F32(b) => CpuStorage::F32(check(&self.dev, s.clone_dtoh(b), "copy to host")),
            CudaBuf::F64(b) => CpuStorage::F64(check(&self.dev, s.clone_dtoh(b), "copy to host")),
        }
    }

    /// A device-side copy.
    pub fn duplicate(&self) -> CudaStorage {
        let s = self.dev.stream();
        let buf = match &self.buf {
            CudaBuf::F32(b) => CudaBuf::F32(check(&self.dev, s.clone_dtod(b), "device copy")),
            CudaBuf::F64(b) => CudaBuf::F64(check(&self.dev, s.clone_dtod(b), "device copy")),
        };
        CudaStorage {
            buf,
            dev: self.dev.clone(),
        }
    }

    pub fn dtype(&self) -> DType {
        match &self.buf {
            CudaBuf::F32(_) => DType::F32,
            CudaBuf::F64(_) => DType::F64,
        }
    }

    pub fn len(&self) -> usize {
        match &self.buf {
            CudaBuf::F32(b) => b.len(),
            CudaBuf::F64(b) => b.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn device(&self) -> &Arc<CudaDevice> {
        &self.dev
    }

    pub fn buf(&self) -> &CudaBuf {
        &self.buf
    }

    pub fn buf_mut(&mut self) -> &mut CudaBuf {
        &mut self.buf
    }

    /// The raw device address of the first element (for kernel arguments,
    /// cuBLAS and cuDNN).
    pub fn device_ptr(&self) -> u64 {
        let s = self.dev.stream();
        // Event tracking is off, so the guard records nothing.
        match &self.buf {
            CudaBuf::F32(b) => b.device_ptr(s).0,
            CudaBuf::F64(b) => b.device_ptr(s).0,
        }
    }
}

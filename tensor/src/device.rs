//! Where a tensor's data lives.

use crate::error::Error;

/// A compute device. `Cuda` always exists as a value so that flags and
/// configuration parse the same everywhere; creating a tensor on it fails
/// with a clear message when the crate was built without the `cuda` feature
/// or no driver is found.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default)]
pub enum Device {
    #[default]
    Cpu,
    Cuda(usize),
}

impl std::fmt::Display for Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Device::Cpu => write!(f, "cpu"),
            Device::Cuda(i) => write!(f, "cuda:{i}"),
        }
    }
}

impl std::str::FromStr for Device {
    type Err = Error;
    /// Parses `cpu`, `cuda` or `cuda:N`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(Device::Cpu),
            "cuda" | "gpu" => Ok(Device::Cuda(0)),
            _ => match s.strip_prefix("cuda:").map(str::parse::<usize>) {
                Some(Ok(i)) => Ok(Device::Cuda(i)),
                _ => Err(Error::UnknownDevice(s.to_string())),
            },
        }
    }
}

/// Why a CUDA request cannot be served without looking further: no CUDA
/// in this build, or (with it) no driver.
pub fn cuda_unavailable() -> Error {
    if cfg!(feature = "cuda") {
        Error::NoDriver
    } else {
        Error::NoCudaSupport
    }
}

/// Bytes taken from a GPU's memory pool: now, at the peak since the last
/// `reset_peak_memory`, and held by the pool (in use or cached).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct MemoryStats {
    pub used_bytes: u64,
    pub peak_used_bytes: u64,
    pub reserved_bytes: u64,
}

/// Wait until the work queued on `device` has finished (nothing to wait for
/// on the CPU). For timing; values copied to the host wait by themselves.
pub fn synchronize(device: Device) -> Result<(), Error> {
    match device {
        Device::Cpu => Ok(()),
        #[cfg(feature = "cuda")]
        Device::Cuda(i) => {
            crate::cuda::CudaDevice::get(i)?.synchronize();
            Ok(())
        }
        #[cfg(not(feature = "cuda"))]
        Device::Cuda(_) => Err(cuda_unavailable()),
    }
}

/// Memory statistics of a GPU (`None` for the CPU).
pub fn memory_stats(device: Device) -> Result<Option<MemoryStats>, Error> {
    match device {
        Device::Cpu => Ok(None),
        #[cfg(feature = "cuda")]
        Device::Cuda(i) => Ok(Some(crate::cuda::CudaDevice::get(i)?.memory_stats())),
        #[cfg(not(feature = "cuda"))]
        Device::Cuda(_) => Err(cuda_unavailable()),
    }
}

/// Start a new peak-memory measurement on a GPU (nothing on the CPU).
pub fn reset_peak_memory(device: Device) -> Result<(), Error> {
    match device {
        Device::Cpu => Ok(()),
        #[cfg(feature = "cuda")]
        Device::Cuda(i) => {
            crate::cuda::CudaDevice::get(i)?.reset_peak_memory();
            Ok(())
        }
        #[cfg(not(feature = "cuda"))]
        Device::Cuda(_) => Err(cuda_unavailable()),
    }
}

/// Whether `device` can be used by this build on this machine.
pub fn check_available(device: Device) -> Result<(), Error> {
    match device {
        Device::Cpu => Ok(()),
        #[cfg(feature = "cuda")]
        Device::Cuda(i) => crate::cuda::CudaDevice::get(i).map(|_| ()),
        #[cfg(not(feature = "cuda"))]
        Device::Cuda(_) => Err(cuda_unavailable()),
    }
}

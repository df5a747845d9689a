//! Storage behind a tensor: one enum over devices, one over element types.

use crate::dtype::DType;

/// Host memory, one variant per element type.
#[derive(Clone, Debug)]
pub enum CpuStorage {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl CpuStorage {
    pub fn dtype(&self) -> DType {
        match self {
            CpuStorage::F32(_) => DType::F32,
            CpuStorage::F64(_) => DType::F64,
        }
    }
    pub fn len(&self) -> usize {
        match self {
            CpuStorage::F32(v) => v.len(),
            CpuStorage::F64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Storage on some device. The CUDA variant joins behind the `cuda` feature;
/// every match on this enum in `tensor` handles it, so code above `tensor`
/// never asks where data lives.
#[derive(Debug)]
pub enum Storage {
    Cpu(CpuStorage),
    #[cfg(feature = "cuda")]
    Cuda(crate::cuda::CudaStorage),
}

impl Storage {
    pub fn dtype(&self) -> DType {
        match self {
            Storage::Cpu(s) => s.dtype(),
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => s.dtype(),
        }
    }
}

/// Apply a generic expression to a `CpuStorage`, binding the typed slice and
/// the element type, and wrap a `Vec` result back into storage.
///
/// `map_cpu!(storage, |v: T| expr)` where `expr: Vec<T>`.
#[macro_export]
macro_rules! map_cpu {
    ($s:expr, |$v:ident : $T:ident| $body:expr) => {
        match $s {
            $crate::storage::CpuStorage::F32($v) => {
                type $T = f32;
                $crate::storage::CpuStorage::F32($body)
            }
            $crate::storage::CpuStorage::F64($v) => {
                type $T = f64;
                $crate::storage::CpuStorage::F64($body)
            }
        }
    };
}

/// Like `map_cpu!` for any result type (no re-wrapping).
#[macro_export]
macro_rules! with_cpu {
    ($s:expr, |$v:ident : $T:ident| $body:expr) => {
        match $s {
            $crate::storage::CpuStorage::F32($v) => {
                type $T = f32;
                $body
            }
            $crate::storage::CpuStorage::F64($v) => {
                type $T = f64;
                $body
            }
        }
    };
}

//! The `Tensor` type: a shape, an element type and contiguous row-major
//! storage on some device, shared behind an `Arc` (clones are cheap).

use std::sync::Arc;

use crate::device::Device;
use crate::dtype::{DType, Element};
use crate::error::Error;
use crate::rng::Rng;
use crate::storage::{CpuStorage, Storage};

#[derive(Clone)]
pub struct Tensor {
    storage: Arc<Storage>,
    shape: Vec<usize>,
}

/// Run `$body` with `$T` bound to the Rust type of `$dtype`.
#[macro_export]
macro_rules! dispatch_dtype {
    ($dtype:expr, $T:ident => $body:expr) => {
        match $dtype {
            $crate::DType::F32 => {
                type $T = f32;
                $body
            }
            $crate::DType::F64 => {
                type $T = f64;
                $body
            }
        }
    };
}

impl Tensor {
    pub(crate) fn from_storage(storage: Storage, shape: Vec<usize>) -> Tensor {
        Tensor {
            storage: Arc::new(storage),
            shape,
        }
    }

    pub(crate) fn from_cpu(storage: CpuStorage, shape: Vec<usize>) -> Tensor {
        debug_assert_eq!(storage.len(), shape.iter().product::<usize>());
        Tensor::from_storage(Storage::Cpu(storage), shape)
    }

    /// A tensor owning `data` with the given shape. Panics when the length
    /// disagrees with the shape (a programming error); see `try_from_vec`.
    pub fn from_vec<T: Element>(data: Vec<T>, shape: &[usize]) -> Tensor {
        Tensor::try_from_vec(data, shape).unwrap_or_else(|e| panic!("from_vec: {e}"))
    }

    /// Like `from_vec`, returning an error for a length that disagrees with
    /// the shape.
    pub fn try_from_vec<T: Element>(data: Vec<T>, shape: &[usize]) -> Result<Tensor, Error> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::ShapeMismatch {
                values: data.len(),
                shape: shape.to_vec(),
                elements: n,
            });
        }
        Ok(Tensor::from_cpu(T::into_storage(data), shape.to_vec()))
    }

    /// A zero-dimensional tensor holding one value.
    pub fn scalar(value: f64, dtype: DType) -> Tensor {
        Tensor::full(&[], value, dtype)
    }

    pub fn full(shape: &[usize], value: f64, dtype: DType) -> Tensor {
        let n = shape.iter().product();
        crate::dispatch_dtype!(dtype, T => Tensor::from_vec(vec![T::from_f64_lossy(value); n], shape))
    }

    pub fn zeros(shape: &[usize], dtype: DType) -> Tensor {
        Tensor::full(shape, 0.0, dtype)
    }

    pub fn ones(shape: &[usize], dtype: DType) -> Tensor {
        Tensor::full(shape, 1.0, dtype)
    }

    pub fn zeros_like(&self) -> Tensor {
        self.full_like(0.0)
    }

    pub fn ones_like(&self) -> Tensor {
        self.full_like(1.0)
    }

    /// A tensor of this one's shape, element type and device filled with
    /// `value` (made where it lives, no copy).
    pub fn full_like(&self, value: f64) -> Tensor {
        Tensor::full_on(&self.shape, value, self.dtype(), self.device())
    }

    /// `full` made directly on `device`.
    pub fn full_on(shape: &[usize], value: f64, dtype: DType, device: Device) -> Tensor {
        match device {
            Device::Cpu => Tensor::full(shape, value, dtype),
            #[cfg(feature = "cuda")]
            Device::Cuda(i) => {
                let dev =
                    crate::cuda::CudaDevice::get(i).unwrap_or_else(|e| panic!("full_on: {e}"));
                let n = shape.iter().product();
                Tensor::from_cuda(
                    crate::ops::elementwise::cuda::full(&dev, dtype, n, value),
                    shape.to_vec(),
                )
            }
            #[cfg(not(feature = "cuda"))]
            Device::Cuda(_) => panic!("full_on: {}", Error::NoCudaSupport),
        }
    }

    /// `zeros` made directly on `device`.
    pub fn zeros_on(shape: &[usize], dtype: DType, device: Device) -> Tensor {
        Tensor::full_on(shape, 0.0, dtype, device)
    }

    /// `start, start + step, …` up to (excluding) `end`, as a 1-D tensor.
    pub fn arange(start: f64, end: f64, step: f64, dtype: DType) -> Tensor {
        assert!(step != 0.0, "arange: step must be non-zero");
        let n = ((end - start) / step).ceil().max(0.0) as usize;
        crate::dispatch_dtype!(dtype, T => Tensor::from_vec(
            (0..n).map(|i| T::from_f64_lossy(start + step * i as f64)).collect::<Vec<T>>(),
            &[n],
        ))
    }

    /// Uniform values in `[low, high)` from a seeded generator.
    pub fn rand_uniform(
        shape: &[usize],
        low: f64,
        high: f64,
        dtype: DType,
        rng: &mut Rng,
    ) -> Tensor {
        let n = shape.iter().product();
        crate::dispatch_dtype!(dtype, T => Tensor::from_vec(
            (0..n).map(|_| T::from_f64_lossy(low + (high - low) * rng.next_f64())).collect::<Vec<T>>(),
            shape,
        ))
    }

    /// Normal values with the given mean and standard deviation.
    pub fn randn(shape: &[usize], mean: f64, std: f64, dtype: DType, rng: &mut Rng) -> Tensor {
        let n = shape.iter().product();
        crate::dispatch_dtype!(dtype, T => Tensor::from_vec(
            (0..n).map(|_| T::from_f64_lossy(mean + std * rng.next_normal())).collect::<Vec<T>>(),
            shape,
        ))
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn dims(&self) -> &[usize] {
        &self.shape
    }

    pub fn ndim(&self) -> usize {
        self.shape.len()
    }

    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Size of dimension `dim` (negative counts from the end).
    pub fn dim(&self, dim: isize) -> usize {
        self.shape[crate::shape::normalize_dim(dim, self.ndim(), "dim")]
    }

    pub fn dtype(&self) -> DType {
        self.storage.dtype()
    }

    pub fn device(&self) -> Device {
        match &*self.storage {
            Storage::Cpu(_) => Device::Cpu,
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => Device::Cuda(s.device().ordinal()),
        }
    }

    /// The GPU buffer, when the tensor lives on a GPU.
    #[cfg(feature = "cuda")]
    pub fn cuda_storage(&self) -> Option<&crate::cuda::CudaStorage> {
        match &*self.storage {
            Storage::Cuda(s) => Some(s),
            Storage::Cpu(_) => None,
        }
    }

    /// The GPU buffer for writing in place (copied first if another tensor
    /// shares it), when the tensor lives on a GPU.
    #[cfg(feature = "cuda")]
    pub(crate) fn cuda_storage_mut(&mut self) -> Option<&mut crate::cuda::CudaStorage> {
        if !matches!(&*self.storage, Storage::Cuda(_)) {
            return None;
        }
        match unique_storage(&mut self.storage) {
            Storage::Cuda(s) => Some(s),
            Storage::Cpu(_) => unreachable!("checked above"),
        }
    }

    #[cfg(feature = "cuda")]
    pub(crate) fn from_cuda(storage: crate::cuda::CudaStorage, shape: Vec<usize>) -> Tensor {
        debug_assert_eq!(storage.len(), shape.iter().product::<usize>());
        Tensor::from_storage(Storage::Cuda(storage), shape)
    }

    pub fn storage(&self) -> &Storage {
        &self.storage
    }

    /// Do two tensors share the same buffer?
    pub fn same_storage(&self, other: &Tensor) -> bool {
        Arc::ptr_eq(&self.storage, &other.storage)
    }

    /// The host buffer. Panics for a tensor on another device: kernels call
    /// this after dispatching on the device.
    pub fn cpu_storage(&self) -> &CpuStorage {
        match &*self.storage {
            Storage::Cpu(s) => s,
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => panic!(
                "host access to a tensor on cuda:{} (shape {:?}): this operation has no CUDA kernel, or the caller must move the tensor with to_device(Device::Cpu) first",
                s.device().ordinal(),
                self.shape
            ),
        }
    }

    /// The host buffer as a typed slice; panics on a dtype mismatch.
    pub fn as_slice<T: Element>(&self) -> &[T] {
        T::slice(self.cpu_storage()).unwrap_or_else(|| {
            panic!(
                "as_slice: tensor holds {}, asked for {}",
                self.dtype(),
                T::DTYPE
            )
        })
    }

    /// Mutable access to the data, copying it first if the buffer is shared.
    pub fn make_mut<T: Element>(&mut self) -> &mut [T] {
        let storage = unique_storage(&mut self.storage);
        match storage {
            Storage::Cpu(s) => {
                let dt = s.dtype();
                T::slice_mut(s).unwrap_or_else(|| {
                    panic!("make_mut: tensor holds {dt}, asked for {}", T::DTYPE)
                })
            }
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => panic!(
                "make_mut: host access to a tensor on cuda:{}; move it with to_device(Device::Cpu) first",
                s.device().ordinal()
            ),
        }
    }

    /// The values, copied to the host and converted to `T`.
    pub fn to_vec<T: Element>(&self) -> Vec<T> {
        let host = self.to_device(Device::Cpu);
        crate::with_cpu!(host.cpu_storage(), |v: S| v
            .iter()
            .map(|&x| T::from_f64_lossy(<S as Element>::to_f64_lossy(x)))
            .collect())
    }

    pub fn to_vec_f64(&self) -> Vec<f64> {
        self.to_vec::<f64>()
    }

    /// The single value of a one-element tensor.
    pub fn item(&self) -> f64 {
        assert_eq!(
            self.numel(),
            1,
            "item: tensor of shape {:?} has more than one value",
            self.shape
        );
        self.to_vec_f64()[0]
    }

    /// A copy converted to another element type (a cheap clone when equal).
    pub fn to_dtype(&self, dtype: DType) -> Tensor {
        if dtype == self.dtype() {
            return self.clone();
        }
        match &*self.storage {
            Storage::Cpu(s) => {
                let out = crate::dispatch_dtype!(dtype, T => T::into_storage(crate::with_cpu!(s, |v: S| v
                    .iter()
                    .map(|&x| T::from_f64_lossy(<S as Element>::to_f64_lossy(x)))
                    .collect::<Vec<T>>())));
                Tensor::from_cpu(out, self.shape.clone())
            }
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => Tensor::from_cuda(
                crate::ops::elementwise::cuda::cast(s, dtype),
                self.shape.clone(),
            ),
        }
    }

    /// The same values on another device (a cheap clone when already there).
    pub fn to_device(&self, device: Device) -> Tensor {
        if device == self.device() {
            return self.clone();
        }
        self.try_to_device(device)
            .unwrap_or_else(|e| panic!("to_device: {e}"))
    }

    /// Like `to_device`, returning an error when the device cannot be
    /// opened (no CUDA build, no driver, no such GPU).
    // Without the `cuda` feature the storage match below has one arm.
    #[allow(clippy::infallible_destructuring_match)]
    pub fn try_to_device(&self, device: Device) -> Result<Tensor, Error> {
        if device == self.device() {
            return Ok(self.clone());
        }
        let host = match &*self.storage {
            Storage::Cpu(s) => s,
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => {
                let on_host = Tensor::from_cpu(s.download(), self.shape.clone());
                return on_host.try_to_device(device);
            }
        };
        match device {
            Device::Cpu => unreachable!("a host tensor returned above"),
            #[cfg(feature = "cuda")]
            Device::Cuda(i) => {
                let dev = crate::cuda::CudaDevice::get(i)?;
                Ok(Tensor::from_cuda(
                    crate::cuda::CudaStorage::upload(&dev, host),
                    self.shape.clone(),
                ))
            }
            #[cfg(not(feature = "cuda"))]
            Device::Cuda(_) => {
                let _ = host;
                Err(Error::NoCudaSupport)
            }
        }
    }

    /// Same data, new shape with the same number of elements (no copy).
    pub fn reshape(&self, shape: &[usize]) -> Tensor {
        let n: usize = shape.iter().product();
        assert_eq!(
            n,
            self.numel(),
            "reshape: cannot view shape {:?} ({} elements) as {:?} ({} elements)",
            self.shape,
            self.numel(),
            shape,
            n
        );
        Tensor {
            storage: self.storage.clone(),
            shape: shape.to_vec(),
        }
    }

    /// Reshape where one entry may be -1, inferred from the others.
    pub fn reshape_infer(&self, shape: &[isize]) -> Tensor {
        let known: usize = shape
            .iter()
            .filter(|&&d| d >= 0)
            .map(|&d| d as usize)
            .product();
        let holes = shape.iter().filter(|&&d| d < 0).count();
        assert!(holes <= 1, "reshape: at most one -1 in {shape:?}");
        let resolved: Vec<usize> = shape
            .iter()
            .map(|&d| {
                if d < 0 {
                    assert!(
                        known > 0 && self.numel().is_multiple_of(known),
                        "reshape: cannot infer -1 in {shape:?} for {:?}",
                        self.shape
                    );
                    self.numel() / known
                } else {
                    d as usize
                }
            })
            .collect();
        self.reshape(&resolved)
    }
}

/// The storage behind `arc`, copied first if another tensor shares it.
fn unique_storage(arc: &mut Arc<Storage>) -> &mut Storage {
    if Arc::get_mut(arc).is_none() {
        let copy = match &**arc {
            Storage::Cpu(s) => Storage::Cpu(s.clone()),
            #[cfg(feature = "cuda")]
            Storage::Cuda(s) => Storage::Cuda(s.duplicate()),
        };
        *arc = Arc::new(copy);
    }
    Arc::get_mut(arc).expect("storage is unique after the copy")
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.to_vec_f64();
        let head: Vec<f64> = v.iter().take(8).copied().collect();
        write!(
            f,
            "Tensor({}, {:?}, {}, [{}{}])",
            self.dtype(),
            self.shape,
            self.device(),
            head.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(", "),
            if v.len() > 8 { ", …" } else { "" }
        )
    }
}

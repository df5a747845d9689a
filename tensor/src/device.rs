//! Where a tensor's data lives.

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
    type Err = String;
    /// Parses `cpu`, `cuda` or `cuda:N`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(Device::Cpu),
            "cuda" | "gpu" => Ok(Device::Cuda(0)),
            _ => match s.strip_prefix("cuda:").map(str::parse::<usize>) {
                Some(Ok(i)) => Ok(Device::Cuda(i)),
                _ => Err(format!(
                    "unknown device '{s}': expected 'cpu', 'cuda' or 'cuda:N'"
                )),
            },
        }
    }
}

/// The message for a CUDA request that cannot be served.
pub fn cuda_unavailable_message() -> String {
    if cfg!(feature = "cuda") {
        "CUDA device requested but no usable CUDA driver was found".to_string()
    } else {
        "CUDA device requested but this build has no CUDA support: rebuild with `--features cuda`"
            .to_string()
    }
}

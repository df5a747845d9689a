//! The environment variables the programs honour, read once at the start
//! of each program and handed to the libraries as settings (the libraries
//! read no environment of their own):
//!
//! - `DISPSEGNET_PROFILE=1`: profile the ops (`autograd::profile`) of the
//!   first thread that records one;
//! - `DISPSEGNET_TF32=1`: let f32 convolutions on a GPU use TF32 tensor
//!   cores (`tensor::cuda::set_allow_tf32`);
//! - `DISPSEGNET_CUDNN_LOG=1`: print each cuDNN algorithm search on stderr
//!   (`tensor::cuda::set_cudnn_log`).
//!
//! A variable is on when its value is `1`; unset or anything else is off.
//! Without the `cuda` feature the two GPU settings have nothing to act on.

use tensor::{DType, Device};

/// The variable that turns on the op profile.
pub const PROFILE_VAR: &str = "DISPSEGNET_PROFILE";
/// The variable that allows TF32 convolutions.
pub const TF32_VAR: &str = "DISPSEGNET_TF32";
/// The variable that logs cuDNN's algorithm searches.
pub const CUDNN_LOG_VAR: &str = "DISPSEGNET_CUDNN_LOG";

/// What the environment asks of the libraries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Settings {
    pub profile: bool,
    pub tf32: bool,
    pub cudnn_log: bool,
}

impl Settings {
    /// The settings given each variable's value (`None`: unset).
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Settings {
        let on = |name: &str| get(name).is_some_and(|v| v == "1");
        Settings {
            profile: on(PROFILE_VAR),
            tf32: on(TF32_VAR),
            cudnn_log: on(CUDNN_LOG_VAR),
        }
    }

    /// The settings of this process's environment (a value that is not
    /// valid Unicode counts as off).
    pub fn from_env() -> Settings {
        Settings::from_vars(|name| std::env::var(name).ok())
    }

    /// Hand the settings to the libraries, for the whole process.
    pub fn apply(&self) {
        autograd::profile::set_enabled(self.profile);
        #[cfg(feature = "cuda")]
        {
            tensor::cuda::set_allow_tf32(self.tf32);
            tensor::cuda::set_cudnn_log(self.cudnn_log);
        }
    }
}

/// The arithmetic of f32 convolutions on a GPU, as the programs'
/// `--precision` flag chooses it (given, it overrides `DISPSEGNET_TF32`).
/// Matrix products (`matmul`) on a GPU, and everything on the CPU, always
/// compute in strict FP32 (f64 in f64).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    /// Strict IEEE FP32 (the default).
    Fp32,
    /// TF32 tensor cores for convolutions: about 3 significant digits per
    /// product, f32 accumulation.
    Tf32,
}

impl Precision {
    /// What the convolutions of a network in `dtype` on `device` compute
    /// in now, as `bench-model` labels its figures: `fp64` for f64, `tf32`
    /// for f32 on a GPU with TF32 allowed, `fp32` otherwise (the CPU
    /// always, whatever `--precision` says).
    pub fn in_effect(device: Device, dtype: DType) -> &'static str {
        match (dtype, device) {
            (DType::F64, _) => "fp64",
            #[cfg(feature = "cuda")]
            (DType::F32, Device::Cuda(_)) if tensor::cuda::allow_tf32() => Precision::Tf32.name(),
            (DType::F32, _) => Precision::Fp32.name(),
        }
    }

    /// Compute in this precision from now on, for the whole process.
    pub fn apply(self) {
        #[cfg(feature = "cuda")]
        tensor::cuda::set_allow_tf32(self == Precision::Tf32);
    }

    /// The flag's spelling (`fp32`, `tf32`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Tf32 => "tf32",
        }
    }
}

/// Read the environment and apply it: the first thing each program does.
pub fn apply_env() -> Settings {
    let s = Settings::from_env();
    s.apply();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn of(vars: &[(&str, &str)]) -> Settings {
        Settings::from_vars(|name| {
            vars.iter()
                .find(|(n, _)| *n == name)
                .map(|(_, v)| v.to_string())
        })
    }

    #[test]
    fn each_variable_is_on_only_at_1() {
        assert_eq!(of(&[]), Settings::default());
        assert_eq!(
            of(&[(PROFILE_VAR, "1")]),
            Settings {
                profile: true,
                ..Settings::default()
            }
        );
        assert_eq!(
            of(&[(TF32_VAR, "1"), (CUDNN_LOG_VAR, "1")]),
            Settings {
                profile: false,
                tf32: true,
                cudnn_log: true,
            }
        );
        for off in ["0", "", "true", "yes", " 1", "1 ", "01", "2"] {
            assert_eq!(
                of(&[(PROFILE_VAR, off), (TF32_VAR, off), (CUDNN_LOG_VAR, off)]),
                Settings::default(),
                "{off:?}"
            );
        }
    }

    #[test]
    fn the_cpu_and_f64_never_compute_in_tf32() {
        // Whatever the process-wide TF32 switch says (no test flips it:
        // `tests/cuda_precision.rs`, a process of its own, does).
        assert_eq!(Precision::in_effect(Device::Cpu, DType::F32), "fp32");
        assert_eq!(Precision::in_effect(Device::Cpu, DType::F64), "fp64");
        assert_eq!(Precision::in_effect(Device::Cuda(0), DType::F64), "fp64");
    }

    #[test]
    fn the_names_are_the_ones_the_readme_gives() {
        let readme = include_str!("../../README.md");
        for name in [PROFILE_VAR, TF32_VAR, CUDNN_LOG_VAR] {
            assert!(readme.contains(&format!("{name}=1")), "{name}");
        }
    }
}

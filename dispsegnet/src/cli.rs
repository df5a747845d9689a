//! What the programs in `src/bin` share.

use std::process::ExitCode;

use crate::train::DataSource;

/// The exit status of a program's `run`: success, or failure after one line
/// on stderr naming what is wrong. (anyhow's own `Termination` would print
/// the error chain over several lines, and a backtrace when RUST_BACKTRACE
/// is set.)
pub fn exit_code(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The flags of a folder of one's own pairs (`--data pairs:DIR`), shared
/// by `train`, `eval` and `infer`.
#[derive(clap::Args, Debug, Clone)]
pub struct PairsFlags {
    /// With --data pairs:DIR: read every pair at this fraction of its size
    /// (0.5: half; area averaging for the images, nearest neighbour for the
    /// ground truth, its values scaled alike).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// With --data pairs:DIR: the value per pixel of disparity of 8-bit PNG
    /// ground truth (1: the values are pixels). 16-bit PNGs are read as
    /// KITTI's (value/256), PFM as floats.
    #[arg(long, value_name = "S")]
    pub disp_scale: Option<f64>,
    /// With --data pairs:DIR: the validation pairs, by name (file stem
    /// without _left, or scene folder), comma-separated; the others train.
    /// Default: the last fifth by name.
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    pub val: Vec<String>,
}

impl PairsFlags {
    /// `data` with these options, if it is a folder of pairs; other data
    /// with any of them given is refused, naming the flag.
    pub fn apply(&self, data: DataSource) -> Result<DataSource, crate::Error> {
        if let DataSource::Pairs(mut p) = data {
            p.scale = self.scale;
            p.disp_scale = self.disp_scale;
            p.val = self.val.clone();
            return Ok(DataSource::Pairs(p));
        }
        let given = [
            ("--scale", self.scale != 1.0),
            ("--disp-scale", self.disp_scale.is_some()),
            ("--val", !self.val.is_empty()),
        ];
        match given.iter().find(|(_, g)| *g) {
            Some((flag, _)) => Err(crate::Error::Setting {
                setting: flag.to_string(),
                problem: "only with --data pairs:DIR".into(),
            }),
            None => Ok(data),
        }
    }
}

/// Where `infer` and `eval` run the network, and in what arithmetic.
#[derive(clap::Args, Debug, Clone)]
pub struct RunFlags {
    /// cpu, or cuda / cuda:N (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    pub device: tensor::Device,
    /// GPU arithmetic of f32 convolutions: fp32 (strict IEEE, the
    /// default) or tf32 (tensor cores); overrides DISPSEGNET_TF32.
    #[arg(long, value_enum)]
    pub precision: Option<crate::settings::Precision>,
}

impl RunFlags {
    /// Check that `--device` can be used (an error naming the flag) and put
    /// `--precision` in effect: the first thing a program does.
    pub fn apply(&self) -> anyhow::Result<()> {
        tensor::device::check_available(self.device)
            .map_err(|e| anyhow::anyhow!("--device {}: {e}", self.device))?;
        if let Some(p) = self.precision {
            p.apply();
        }
        Ok(())
    }

    /// The network of `checkpoint` (see [`crate::weights::load_model`]) on
    /// `--device`.
    pub fn load_model(
        &self,
        checkpoint: &std::path::Path,
        preset: Option<crate::model::Preset>,
    ) -> anyhow::Result<crate::model::DispSegNet> {
        use layers::Module;
        let model = crate::weights::load_model(checkpoint, preset)?;
        model.to_device(self.device);
        Ok(model)
    }
}

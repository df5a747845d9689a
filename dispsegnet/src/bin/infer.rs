//! `infer`: one stereo pair (any size) and a checkpoint give disparity
//! (16-bit KITTI PNG and colour), segmentation (Cityscapes palette), an
//! error map when ground truth is given, and a PLY point cloud.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dispsegnet::data::png_io::{read_disparity, read_rgb8};
use dispsegnet::data::rgb8_to_chw;
use dispsegnet::evaluate::{model_dtype, predict};
use dispsegnet::model::Preset;
use dispsegnet::output::{
    write_disparity_color_png, write_disparity_png, write_error_map_png, write_point_cloud,
    write_segmentation_png, CloudSource, PlyFormat,
};
use dispsegnet::weights::load_model;
use tensor::Tensor;

/// Run DispSegNet on one stereo pair.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Left image (8-bit PNG).
    #[arg(long)]
    left: PathBuf,
    /// Right image, the same size.
    #[arg(long)]
    right: PathBuf,
    /// Checkpoint written by `train`, or a PyTorch state_dict as safetensors.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, default_value = "runs/infer")]
    out: PathBuf,
    /// Ground-truth disparity (KITTI 16-bit PNG) for an error map.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Focal length in pixels, for the point cloud (KITTI: about 721).
    #[arg(long, default_value_t = 721.5377, value_parser = positive)]
    focal: f64,
    /// Baseline in metres (KITTI: 0.54).
    #[arg(long, default_value_t = 0.54, value_parser = positive)]
    baseline: f64,
    /// Also write every output tensor to this safetensors file.
    #[arg(long)]
    raw: Option<PathBuf>,
    /// Preset, for a state_dict without metadata (default: from the file).
    #[arg(long)]
    preset: Option<Preset>,
    /// Post-process the disparity (SPEC §5: left-right check, 5×5 median
    /// of the failure mask, fill from the left) before writing it; the
    /// disparity PNGs, the error map and the point cloud show it.
    #[arg(long)]
    postprocess: bool,
    /// GPU arithmetic of f32 convolutions: fp32 (strict IEEE, the
    /// default) or tf32 (tensor cores); overrides DISPSEGNET_TF32.
    #[arg(long, value_enum)]
    precision: Option<dispsegnet::settings::Precision>,
}

fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err(format!("'{s}' must be a positive number")),
        Err(_) => Err(format!("'{s}' is not a number")),
    }
}

fn write_raw(path: &Path, tensors: &[(String, Tensor)]) -> Result<()> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, t)| {
            t.to_vec_f64()
                .iter()
                .flat_map(|v| (*v as f32).to_le_bytes())
                .collect()
        })
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .zip(&bytes)
        .map(|((n, t), b)| {
            let view = safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                t.shape().to_vec(),
                b,
            )
            .expect("sizes agree by construction");
            (n.clone(), view)
        })
        .collect();
    let data = safetensors::serialize(views, None)
        .with_context(|| format!("{}: cannot encode", path.display()))?;
    layers::write_atomic(path, &data)?;
    Ok(())
}

fn run(args: &Args) -> Result<()> {
    if let Some(p) = args.precision {
        p.apply();
    }
    if args.out.exists() && !args.out.is_dir() {
        bail!("--out {}: exists and is not a folder", args.out.display());
    }
    if let Some(raw) = &args.raw {
        if raw.is_dir() {
            bail!("--raw {}: is a folder; give a file name", raw.display());
        }
        if let Some(d) = raw
            .parent()
            .filter(|d| !d.as_os_str().is_empty() && !d.is_dir())
        {
            bail!(
                "--raw {}: the folder {} does not exist",
                raw.display(),
                d.display()
            );
        }
    }
    // Read and check every input before anything is written.
    let left = read_rgb8(&args.left)?;
    let right = read_rgb8(&args.right)?;
    if (left.width, left.height) != (right.width, right.height) {
        bail!(
            "{}: size {}x{} (WxH) differs from the left image {} ({}x{})",
            args.right.display(),
            right.width,
            right.height,
            args.left.display(),
            left.width,
            left.height
        );
    }
    let (w, h) = (left.width, left.height);
    let gt = match &args.gt {
        Some(p) => {
            let g = read_disparity(p)?;
            if (g.width, g.height) != (w, h) {
                bail!(
                    "{}: ground truth is {}x{}, the images {w}x{h}",
                    p.display(),
                    g.width,
                    g.height
                );
            }
            Some(g.data)
        }
        None => None,
    };
    let model = load_model(&args.checkpoint, args.preset)?;
    let dtype = model_dtype(&model);
    let to_tensor =
        |rgb: &[u8]| Tensor::from_vec(rgb8_to_chw(rgb, h, w), &[1, 3, h, w]).to_dtype(dtype);
    let pred = predict(&model, &to_tensor(&left.data), &to_tensor(&right.data));

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let disp = if args.postprocess {
        pred.postprocessed()
    } else {
        pred.disp.clone()
    };
    let disp: Vec<f32> = disp.to_vec_f64().into_iter().map(|v| v as f32).collect();
    let classes = pred.classes();
    let maxdisp = model.config().maxdisp as f32;
    write_disparity_png(&args.out.join("disparity.png"), &disp, w, h)?;
    write_disparity_color_png(
        &args.out.join("disparity_color.png"),
        &disp,
        w,
        h,
        Some(maxdisp),
    )?;
    write_segmentation_png(&args.out.join("segmentation.png"), &classes, w, h)?;
    if let Some(gt) = &gt {
        write_error_map_png(&args.out.join("error.png"), &disp, gt, None, w, h)?;
    }
    let cloud = CloudSource {
        width: w,
        height: h,
        disparity: &disp,
        rgb: &left.data,
        classes: Some(&classes),
        focal: args.focal,
        baseline: args.baseline,
    };
    let points = write_point_cloud(
        &args.out.join("points.ply"),
        &cloud,
        PlyFormat::BinaryLittleEndian,
    )?;
    if let Some(raw) = &args.raw {
        write_raw(raw, &pred.raw)?;
    }
    println!(
        "wrote {} ({} points in points.ply)",
        args.out.display(),
        points
    );
    Ok(())
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

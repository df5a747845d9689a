//! `infer`: one stereo pair (any size, PNG or JPEG), or every pair of a
//! data set (`--data pairs:DIR`), and a checkpoint give disparity (16-bit
//! KITTI PNG, PFM and colour), segmentation (Cityscapes palette), an error
//! map when ground truth is given, and a PLY point cloud. `--scale` runs
//! the network at a fraction of the size and brings the outputs back.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;
use dispsegnet::cli::{PairsFlags, RunFlags};
use dispsegnet::data::image_file::{read_color, read_disparity_file};
use dispsegnet::data::Split;
use dispsegnet::maps::{predict_pair, write_maps, MapOptions, Pair};
use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::train::{open_split, DataSource, TrainConfig};
use tensor::Tensor;

/// Run DispSegNet on one stereo pair, or on every pair of a data set.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    /// Left image (8-bit PNG or JPEG).
    #[arg(long, required_unless_present = "data", conflicts_with = "data")]
    left: Option<PathBuf>,
    /// Right image, the same size.
    #[arg(long, required_unless_present = "data", conflicts_with = "data")]
    right: Option<PathBuf>,
    /// Instead of --left/--right, every pair of a data set, as `train
    /// --data` takes it (pairs:DIR, kitti:DIR, ...; --batch is the same
    /// flag): the outputs of pair NAME go to OUT/NAME/.
    #[arg(long, alias = "batch", value_name = "SOURCE")]
    data: Option<DataSource>,
    /// With --data: which pairs (all, train or val; see `eval --split`).
    #[arg(long, default_value = "all", requires = "data")]
    split: Split,
    #[command(flatten)]
    pairs: PairsFlags,
    /// Checkpoint written by `train`, or a PyTorch state_dict as safetensors.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, default_value = "runs/infer")]
    out: PathBuf,
    /// Ground-truth disparity for an error map: KITTI 16-bit PNG, PFM, or
    /// an 8-bit PNG with --disp-scale.
    #[arg(long, conflicts_with = "data")]
    gt: Option<PathBuf>,
    /// Focal length in pixels, for the point cloud (KITTI: about 721).
    #[arg(long, default_value_t = 721.5377, value_parser = positive)]
    focal: f64,
    /// Baseline in metres (KITTI: 0.54).
    #[arg(long, default_value_t = 0.54, value_parser = positive)]
    baseline: f64,
    /// Also write every output tensor to this safetensors file (one pair).
    #[arg(long, conflicts_with = "data")]
    raw: Option<PathBuf>,
    /// Preset, for a state_dict without metadata (default: from the file).
    #[arg(long)]
    preset: Option<Preset>,
    /// Post-process the disparity (SPEC §5: left-right check, 5×5 median
    /// of the failure mask, fill from the left) before writing it; the
    /// disparity PNGs, the error map and the point cloud show it.
    #[arg(long)]
    postprocess: bool,
    #[command(flatten)]
    run: RunFlags,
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

/// The maps of `pair` into `out` as the flags say (and --raw's file);
/// returns the point count.
fn infer_pair(model: &DispSegNet, args: &Args, pair: &Pair, out: &Path) -> Result<usize> {
    let opts = MapOptions {
        postprocess: args.postprocess,
        focal: args.focal,
        baseline: args.baseline,
    };
    let pred = predict_pair(model, pair, args.pairs.scale);
    let written = write_maps(model, pair, &pred, &opts, out)?;
    if let Some(raw) = &args.raw {
        write_raw(raw, &pred.raw)?;
    }
    Ok(written.points)
}

/// The pair of --left, --right and --gt, checked before anything is written.
fn read_pair(args: &Args, left: &Path, right: &Path) -> Result<Pair> {
    let l = read_color(left)?;
    let r = read_color(right)?;
    if (l.width, l.height) != (r.width, r.height) {
        bail!(
            "{}: size {}x{} (WxH) differs from the left image {} ({}x{})",
            right.display(),
            r.width,
            r.height,
            left.display(),
            l.width,
            l.height
        );
    }
    let gt = match &args.gt {
        Some(p) => {
            let g = read_disparity_file(p, args.pairs.disp_scale)?;
            if (g.width, g.height) != (l.width, l.height) {
                bail!(
                    "{}: ground truth is {}x{}, the images {}x{}",
                    p.display(),
                    g.width,
                    g.height,
                    l.width,
                    l.height
                );
            }
            Some(g.data)
        }
        None => None,
    };
    Ok(Pair {
        left: l,
        right: r,
        gt,
    })
}

fn run(args: &Args) -> Result<()> {
    args.run.apply()?;
    if args.out.exists() && !args.out.is_dir() {
        bail!("--out {}: exists and is not a folder", args.out.display());
    }
    if !(args.pairs.scale.is_finite() && args.pairs.scale > 0.0) {
        bail!(
            "--scale {}: must be a positive number (0.5: half the size)",
            args.pairs.scale
        );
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
    let (Some(data), None) = (&args.data, &args.left) else {
        let (Some(left), Some(right)) = (&args.left, &args.right) else {
            unreachable!("clap requires --left and --right without --data");
        };
        // Read and check every input before anything is written.
        let pair = read_pair(args, left, right)?;
        let model = args.run.load_model(&args.checkpoint, args.preset)?;
        let points = infer_pair(&model, args, &pair, &args.out)?;
        println!(
            "wrote {} ({points} points in points.ply)",
            args.out.display()
        );
        return Ok(());
    };
    // Pairs are read at their size; --scale is applied here, so that the
    // outputs come back at the size of the user's images.
    let reading = PairsFlags {
        scale: 1.0,
        ..args.pairs.clone()
    };
    let data = reading.apply(data.clone())?;
    let cfg = TrainConfig {
        data,
        ..TrainConfig::default()
    };
    let ds = open_split(&cfg, args.split, false)?;
    if ds.is_empty() {
        bail!(
            "--data: --split {} holds no pairs (try --split all)",
            args.split.name()
        );
    }
    let model = args.run.load_model(&args.checkpoint, args.preset)?;
    for i in 0..ds.len() {
        let s = ds.get(i)?;
        let out = args.out.join(&s.name);
        let points = infer_pair(&model, args, &Pair::of_sample(&s), &out)?;
        println!("{}: wrote {} ({points} points)", s.name, out.display());
    }
    println!("{} pairs from {}", ds.len(), ds.source());
    Ok(())
}

fn main() -> ExitCode {
    dispsegnet::settings::apply_env();
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

//! `synth`: writes synthetic stereo street scenes with exact disparity and
//! labels in the KITTI 2015 layout.
//!
//! `synth --out DIR --count N --size HxW --seed S [--max-disp D] [--focal F] [--baseline B]`

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use dispsegnet::data::synth::{generate, pair_name, write_dataset, SynthConfig};
use dispsegnet::train::parse_size;
use indicatif::{ProgressBar, ProgressStyle};

/// `--size`: HxW as every program reads it, and within the sizes the
/// generator makes (8x8 at least).
fn parse_image_size(s: &str) -> anyhow::Result<(usize, usize)> {
    let (h, w) = parse_size(s)?;
    SynthConfig::new(h, w).validate()?;
    Ok((h, w))
}

fn parse_positive(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("'{s}' must be positive"))
    }
}

fn parse_max_disp(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if (4.0..=255.0).contains(&v) {
        Ok(v)
    } else {
        // 16-bit KITTI files hold disparities below 256.
        Err(format!("{v} must lie in [4, 255]"))
    }
}

/// Generate synthetic rectified stereo street scenes (KITTI layout).
#[derive(Parser, Debug)]
#[command(name = "synth", version)]
struct Args {
    /// Output folder; pairs go to DIR/training/{image_2,image_3,disp_occ_0,disp_noc_0,semantic}.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Number of pairs.
    #[arg(long, value_name = "N", default_value_t = 200)]
    count: usize,
    /// Image size, height x width.
    #[arg(long, value_name = "HxW", value_parser = parse_image_size, default_value = "256x512")]
    size: (usize, usize),
    /// Seed; the same seed gives the same pairs.
    #[arg(long, value_name = "S", default_value_t = 0)]
    seed: u64,
    /// Disparities stay below this (pixels).
    #[arg(long, value_name = "D", value_parser = parse_max_disp, default_value_t = 64.0)]
    max_disp: f64,
    /// Focal length in pixels (default 0.7 x width).
    #[arg(long, value_name = "F", value_parser = parse_positive)]
    focal: Option<f64>,
    /// Baseline in metres.
    #[arg(long, value_name = "B", value_parser = parse_positive, default_value_t = 0.54)]
    baseline: f64,
    /// Also write a preview (images, disparity, labels) of the first N pairs to DIR/preview.
    #[arg(long, value_name = "N", default_value_t = 0)]
    preview: usize,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "T")]
    threads: Option<usize>,
}

fn main() -> ExitCode {
    dispsegnet::cli::exit_code(run(&Args::parse()))
}

fn run(args: &Args) -> anyhow::Result<()> {
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t.max(1))
            .build_global()
            .context("cannot start the thread pool")?;
    }
    let cfg = SynthConfig {
        height: args.size.0,
        width: args.size.1,
        max_disp: args.max_disp,
        focal: args.focal,
        baseline: args.baseline,
    };
    cfg.validate()?;
    if args.count == 0 {
        anyhow::bail!("--count 0: nothing to generate");
    }
    // Never write over a data set that is there (it may be a real one).
    let left = args.out.join("training").join("image_2");
    if std::fs::read_dir(&left).is_ok_and(|mut d| d.next().is_some()) {
        anyhow::bail!(
            "--out {}: already holds a data set ({} is not empty); choose another --out",
            args.out.display(),
            left.display()
        );
    }
    let bar = ProgressBar::new(args.count as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} pairs  {per_sec}  eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t0 = Instant::now();
    let dir = write_dataset(&args.out, &cfg, args.count, args.seed, &|| bar.inc(1))
        .with_context(|| format!("writing synthetic pairs to {}", args.out.display()))?;
    bar.finish();
    for i in 0..args.preview.min(args.count) {
        let pair = generate(&cfg, args.seed, i as u64);
        pair.write_preview(&args.out.join("preview"), &pair_name(i), cfg.max_disp)?;
    }
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "wrote {} pairs of {}x{} to {} in {:.2} s ({:.2} pairs/s); focal {:.2} px, baseline {} m",
        args.count,
        cfg.height,
        cfg.width,
        dir.display(),
        secs,
        args.count as f64 / secs.max(1e-9),
        cfg.focal(),
        cfg.baseline
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_are_checked() {
        let size = |s: &str| parse_image_size(s).map_err(|e| e.to_string());
        assert_eq!(size("256x512"), Ok((256, 512)));
        assert_eq!(size("64X128"), Ok((64, 128)));
        assert!(size("256").unwrap_err().contains("'256' is not a size HxW"));
        assert!(size("4x4").unwrap_err().contains("4x4 is too small"));
        assert!(size("ax4").unwrap_err().contains("height 'a'"));
        assert_eq!(parse_max_disp("64"), Ok(64.0));
        assert!(parse_max_disp("300").is_err() && parse_max_disp("x").is_err());
        assert!(parse_positive("0").is_err() && parse_positive("-1").is_err());
        assert_eq!(parse_positive("0.54"), Ok(0.54));
        let a = Args::try_parse_from(["synth", "--out", "d", "--count", "3", "--size", "32x64"])
            .unwrap();
        assert_eq!((a.count, a.size, a.seed), (3, (32, 64), 0));
        assert!(Args::try_parse_from(["synth", "--count", "3"]).is_err());
        let e = Args::try_parse_from(["synth", "--out", "d", "--max-disp", "500"]).unwrap_err();
        assert!(e.to_string().contains("--max-disp"));
    }
}

//! Synthetic rectified stereo street scenes with exact ground truth.
//!
//! A scene ([`scene::build`]) is a set of primitives in world coordinates
//! with materials whose colour depends only on the world point; both views
//! are ray-cast ([`render::render`]) through a rectified pinhole pair with
//! focal length f, principal point (cx, cy) and baseline B, so every left
//! pixel's disparity is exactly f·B/Z of the surface it sees, and its label
//! is exactly the label of that surface. Sky is at infinity and gets no
//! ground truth (0), as in KITTI. Everything is deterministic for
//! (seed, index): scene `i` of seed `s` is the same however many are made and
//! on however many threads.
//!
//! [`write_dataset`] writes the KITTI layout: `training/image_2`,
//! `image_3`, `disp_occ_0`, `disp_noc_0` (16-bit, d·256), `semantic`
//! (Cityscapes label ids) and `training/calib.txt` (focal, baseline, cx, cy).

pub mod geom;
pub mod material;
pub mod noise;
pub mod render;
pub mod scene;

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use tensor::Rng;

use super::kitti::Calib;
use super::labels::map_label_ids;
use super::png_io::{write_disparity, write_gray8, write_rgb8};
use super::{rgb8_to_chw, DataError, Dataset, Split, StereoSample};

/// The version of the generator: the scenes that a (seed, index) gives.
/// Raise it with every change that makes other pairs from the same
/// settings (the fingerprint test below fails until then): a generated set
/// on disk records the version that made it, and one of another version is
/// made again rather than reused. Version 2 is the generator since commit
/// 57ce8aa (drawing from `tensor::Rng`); the markers of earlier builds
/// record no version.
pub const GENERATOR_VERSION: u32 = 2;

/// Image size, disparity range and camera of generated pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    pub height: usize,
    pub width: usize,
    /// Every pixel's disparity stays below `max_disp − 1`.
    pub max_disp: f64,
    /// Focal length in pixels; `None` = 0.7 · width.
    pub focal: Option<f64>,
    /// Baseline in metres (KITTI: 0.54).
    pub baseline: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            height: 256,
            width: 512,
            max_disp: 64.0,
            focal: None,
            baseline: 0.54,
        }
    }
}

impl SynthConfig {
    pub fn new(height: usize, width: usize) -> Self {
        SynthConfig {
            height,
            width,
            ..Default::default()
        }
    }

    pub fn focal(&self) -> f64 {
        self.focal.unwrap_or(0.7 * self.width as f64)
    }

    /// Smallest depth allowed: f·B / (max_disp − 1).
    pub fn z_near(&self) -> f64 {
        self.focal() * self.baseline / (self.max_disp - 1.0).max(0.5)
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), DataError> {
        if self.height < 8 || self.width < 8 {
            return Err(DataError::Invalid(format!(
                "image size {}x{} is too small (at least 8x8)",
                self.height, self.width
            )));
        }
        if self.height * self.width > 1 << 26 {
            return Err(DataError::Invalid(format!(
                "image size {}x{} is too large",
                self.height, self.width
            )));
        }
        if !(self.max_disp.is_finite() && self.max_disp >= 4.0 && self.max_disp <= 255.0) {
            return Err(DataError::Invalid(format!(
                "max disparity {} must lie in [4, 255]",
                self.max_disp
            )));
        }
        let f = self.focal();
        if !(f.is_finite() && f > 0.0) {
            return Err(DataError::Invalid(format!(
                "focal length {f} must be positive"
            )));
        }
        if !(self.baseline.is_finite() && self.baseline > 0.0) {
            return Err(DataError::Invalid(format!(
                "baseline {} must be positive",
                self.baseline
            )));
        }
        Ok(())
    }
}

/// One generated pair with its ground truth.
#[derive(Debug, Clone)]
pub struct SynthPair {
    pub height: usize,
    pub width: usize,
    /// Interleaved 8-bit RGB.
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    /// Cityscapes label ids of the left and right views.
    pub labels_left: Vec<u8>,
    pub labels_right: Vec<u8>,
    /// Exact left disparity (pixels); 0 = sky (no ground truth).
    pub disp_occ: Vec<f32>,
    /// Same, on pixels visible in both views; 0 elsewhere.
    pub disp_noc: Vec<f32>,
    pub calib: Calib,
}

/// Generates pair `index` of `seed`.
pub fn generate(cfg: &SynthConfig, seed: u64, index: u64) -> SynthPair {
    let mut rng = Rng::derive(seed, index);
    let mut sc = scene::build(cfg, &mut rng);
    let z_near = cfg.z_near();
    let mut r = render::render(&sc, z_near);
    // Drop whatever comes nearer than the disparity range allows and render
    // again (rare: only where the random layout put something by the camera).
    for _ in 0..8 {
        if r.too_near.is_empty() {
            break;
        }
        let drop: Vec<usize> = r
            .too_near
            .iter()
            .copied()
            .filter(|&k| sc.objects[k].removable)
            .collect();
        if drop.is_empty() {
            break;
        }
        let mut k = 0usize;
        sc.objects.retain(|_| {
            let keep = !drop.contains(&k);
            k += 1;
            keep
        });
        r = render::render(&sc, z_near);
    }
    let cam = sc.cam;
    SynthPair {
        height: cfg.height,
        width: cfg.width,
        left: r.left,
        right: r.right,
        labels_left: r.labels_left,
        labels_right: r.labels_right,
        disp_occ: r.disp_occ,
        disp_noc: r.disp_noc,
        calib: Calib {
            focal: cam.f,
            baseline: cam.baseline,
            cx: cam.cx,
            cy: cam.cy,
        },
    }
}

/// Quantises disparity as the 16-bit PNG stores it.
fn quantise(d: &[f32]) -> Vec<f32> {
    d.iter()
        .map(|&x| {
            if x > 0.0 {
                ((x * 256.0).round().clamp(1.0, 65535.0)) / 256.0
            } else {
                0.0
            }
        })
        .collect()
}

impl SynthPair {
    /// As a sample: images scaled to [−1, 1], labels as train ids,
    /// disparity quantised to 1/256 pixel like the files.
    pub fn to_sample(&self, name: &str) -> StereoSample {
        let (h, w) = (self.height, self.width);
        let labels = map_label_ids(&self.labels_left, w, Path::new(name))
            .expect("the generator writes only Cityscapes label ids");
        StereoSample {
            height: h,
            width: w,
            left: rgb8_to_chw(&self.left, h, w),
            right: rgb8_to_chw(&self.right, h, w),
            disp_occ: Some(quantise(&self.disp_occ)),
            disp_noc: Some(quantise(&self.disp_noc)),
            labels: Some(labels),
            name: name.to_string(),
        }
    }

    /// Writes this pair as `<name>.png` into the KITTI folders under `dir`
    /// (the folder that holds `image_2`).
    pub fn write_kitti(&self, dir: &Path, name: &str) -> Result<(), DataError> {
        let (h, w) = (self.height, self.width);
        let file = format!("{name}.png");
        write_rgb8(&dir.join("image_2").join(&file), &self.left, w, h)?;
        write_rgb8(&dir.join("image_3").join(&file), &self.right, w, h)?;
        write_disparity(&dir.join("disp_occ_0").join(&file), &self.disp_occ, w, h)?;
        write_disparity(&dir.join("disp_noc_0").join(&file), &self.disp_noc, w, h)?;
        write_gray8(&dir.join("semantic").join(&file), &self.labels_left, w, h)
    }
}

impl SynthPair {
    /// Writes a preview for eyes: left | right on top, disparity (`disp_noc`
    /// in the KITTI false colours over 0..`max_disp`, black = none) | labels
    /// in the Cityscapes palette below, as `<dir>/<name>.png`.
    pub fn write_preview(&self, dir: &Path, name: &str, max_disp: f64) -> Result<(), DataError> {
        let (h, w) = (self.height, self.width);
        let ww = 2 * w;
        let mut out = vec![0u8; 3 * ww * 2 * h];
        for y in 0..h {
            for x in 0..w {
                let k = y * w + x;
                let put = |out: &mut Vec<u8>, yy: usize, xx: usize, c: [u8; 3]| {
                    let o = 3 * (yy * ww + xx);
                    out[o..o + 3].copy_from_slice(&c);
                };
                put(
                    &mut out,
                    y,
                    x,
                    [self.left[3 * k], self.left[3 * k + 1], self.left[3 * k + 2]],
                );
                put(
                    &mut out,
                    y,
                    w + x,
                    [
                        self.right[3 * k],
                        self.right[3 * k + 1],
                        self.right[3 * k + 2],
                    ],
                );
                let d = self.disp_noc[k] as f64;
                let c = if d > 0.0 {
                    crate::output::false_color((d / max_disp) as f32)
                } else {
                    [0, 0, 0]
                };
                put(&mut out, h + y, x, c);
                let t = super::labels::label_to_train(self.labels_left[k]).unwrap_or(255);
                put(&mut out, h + y, w + x, super::labels::train_id_color(t));
            }
        }
        write_rgb8(&dir.join(format!("{name}.png")), &out, ww, 2 * h)
    }
}

/// KITTI-style name of pair `i`.
pub fn pair_name(i: usize) -> String {
    format!("{i:06}_10")
}

/// Generates `count` pairs into `out/training/` (KITTI layout) with
/// `calib.txt`; `progress` is called once per pair written. Returns the
/// folder holding `image_2`.
pub fn write_dataset(
    out: &Path,
    cfg: &SynthConfig,
    count: usize,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<PathBuf, DataError> {
    cfg.validate()?;
    let dir = out.join("training");
    for sub in ["image_2", "image_3", "disp_occ_0", "disp_noc_0", "semantic"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).map_err(|e| DataError::Write {
            path: p.clone(),
            msg: e.to_string(),
        })?;
    }
    let focal = cfg.focal();
    // Every pair has its principal point at the image centre.
    let calib = Calib {
        focal,
        baseline: cfg.baseline,
        cx: (cfg.width as f64 - 1.0) * 0.5,
        cy: (cfg.height as f64 - 1.0) * 0.5,
    };
    calib.write(
        &dir.join("calib.txt"),
        &format!(
            "dispsegnet synth: {count} pairs {}x{} (HxW), seed {seed}, max disparity {}\nZ = focal * baseline / d",
            cfg.height, cfg.width, cfg.max_disp
        ),
    )?;
    (0..count).into_par_iter().try_for_each(|i| {
        let pair = generate(cfg, seed, i as u64);
        pair.write_kitti(&dir, &pair_name(i))?;
        progress();
        Ok::<(), DataError>(())
    })?;
    Ok(dir)
}

/// Pairs generated on the fly (in the loader's background threads), without
/// touching the disk.
#[derive(Debug, Clone)]
pub struct SynthDataset {
    pub cfg: SynthConfig,
    pub seed: u64,
    /// Index of the first pair (so disjoint train/val sets can share a seed).
    pub offset: u64,
    pub count: usize,
}

impl SynthDataset {
    /// Pairs 0..count of `seed`.
    pub fn new(cfg: SynthConfig, seed: u64, count: usize) -> Result<Self, DataError> {
        Self::split(cfg, seed, count, Split::All)
    }

    /// The `split` of pairs 0..count of `seed`, as a folder of `count`
    /// written pairs would be split (validation: the last `round(count/5)`).
    pub fn split(
        cfg: SynthConfig,
        seed: u64,
        count: usize,
        split: Split,
    ) -> Result<Self, DataError> {
        cfg.validate()?;
        let r = split.range(count);
        Ok(SynthDataset {
            cfg,
            seed,
            offset: r.start as u64,
            count: r.len(),
        })
    }
}

impl Dataset for SynthDataset {
    fn len(&self) -> usize {
        self.count
    }
    fn get(&self, i: usize) -> Result<StereoSample, DataError> {
        if i >= self.count {
            return Err(DataError::Index {
                index: i,
                len: self.count,
            });
        }
        let k = self.offset + i as u64;
        Ok(generate(&self.cfg, self.seed, k).to_sample(&pair_name(k as usize)))
    }
    fn has_disparity(&self) -> bool {
        true
    }
    fn has_labels(&self) -> bool {
        true
    }
    fn name(&self, i: usize) -> String {
        pair_name((self.offset + i as u64) as usize)
    }
    fn calib(&self) -> Option<Calib> {
        Some(Calib {
            focal: self.cfg.focal(),
            baseline: self.cfg.baseline,
            cx: (self.cfg.width as f64 - 1.0) * 0.5,
            cy: (self.cfg.height as f64 - 1.0) * 0.5,
        })
    }
}

#[cfg(test)]
mod fingerprint {
    use super::*;

    /// FNV-1a over bytes.
    fn fnv(bytes: impl Iterator<Item = u8>) -> u64 {
        bytes.fold(0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    #[test]
    fn the_generator_makes_the_pairs_of_its_version() {
        let p = generate(&SynthConfig::new(32, 64), 3, 1);
        // Everything a set holds: the images, both views' labels and the
        // ground truth `eval` scores against (its bits).
        let disp = p
            .disp_occ
            .iter()
            .chain(&p.disp_noc)
            .flat_map(|v| v.to_le_bytes());
        let got = fnv(p
            .left
            .iter()
            .chain(&p.right)
            .chain(&p.labels_left)
            .chain(&p.labels_right)
            .copied()
            .chain(disp));
        assert_eq!(
            (GENERATOR_VERSION, got),
            (2, 0x9dcb_20cf_6c28_1c7f),
            "the generator makes other pairs than version {GENERATOR_VERSION}'s: raise \
             GENERATOR_VERSION and record the new fingerprint here"
        );
    }
}

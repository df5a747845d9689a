//! A folder of one's own stereo pairs (`--data pairs:DIR`), in whichever of
//! three layouts it is found, PNG or JPEG of any size:
//!
//! - `left/` and `right/`: the same file stem in each (`left/a.jpg`,
//!   `right/a.jpg`); ground truth, if any, in `disp/` under that stem;
//! - `NAME_left.EXT` and `NAME_right.EXT` side by side; ground truth in
//!   `disp/NAME.EXT`;
//! - Middlebury scenes: `im0.EXT` (left) and `im1.EXT` (right) in `DIR`
//!   itself or in one folder per scene; ground truth `disp0.pfm` or
//!   `disp0GT.pfm` (or a PNG of that name) beside them.
//!
//! Ground truth is optional and used for evaluation only (training is
//! unsupervised): `.pfm` (Middlebury, +∞ unknown), a 16-bit PNG (KITTI,
//! value/256), or an 8-bit PNG with [`PairsSource::disp_scale`]. Where a
//! layout's ground-truth folder exists every pair must have its file.
//!
//! [`PairsSource::scale`] reads every pair at a fraction of its size (area
//! averaging for the images, nearest neighbour for the ground truth, its
//! values scaled alike). The validation split is the pairs
//! [`PairsSource::val`] names, or by default the last `round(n / 5)` by
//! name, as for KITTI.
//!
//! Everything that can be checked without decoding is checked when the
//! folder is opened, so that a bad folder fails before training starts, with
//! one error naming the file: a left image without its right one (or the
//! reverse), a pair of two sizes, ground truth of another size, a missing
//! ground-truth file, an 8-bit ground truth without its scale, a folder
//! without pairs.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::image_file::{
    check_disparity_depth, dimensions, read_color, read_disparity_file, resize_area,
    resize_disparity, scaled_size, IMAGE_EXTENSIONS,
};
use super::{rgb8_to_chw, DataError, Dataset, Split, StereoSample};

/// A folder of pairs and how to read it (what `--data pairs:DIR`,
/// `--scale`, `--disp-scale` and `--val` say).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairsSource {
    pub dir: PathBuf,
    /// Read every pair at this fraction of its size (1: as it is).
    pub scale: f64,
    /// 8-bit PNG ground truth: its value per pixel of disparity.
    pub disp_scale: Option<f64>,
    /// The pairs of the validation split, by name (empty: the last fifth).
    pub val: Vec<String>,
    /// The training split only: each pair once at each of these fractions
    /// of `scale` (include 1 to keep the pairs' size), as that many
    /// samples (`train --crop-scales`: crops of several scales; an option
    /// beyond the SPEC). Empty: `scale` alone.
    #[serde(default)]
    pub crop_scales: Vec<f64>,
}

impl PairsSource {
    /// The folder at full size, no 8-bit scale, the default split.
    pub fn new(dir: impl Into<PathBuf>) -> PairsSource {
        PairsSource {
            dir: dir.into(),
            scale: 1.0,
            disp_scale: None,
            val: Vec::new(),
            crop_scales: Vec::new(),
        }
    }
}

/// The files of one pair.
#[derive(Debug, Clone)]
struct PairFiles {
    name: String,
    /// The scale it is read at (the source's, or one of its crop scales).
    scale: f64,
    left: PathBuf,
    right: PathBuf,
    disp: Option<PathBuf>,
}

/// Which layout a folder was read in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    LeftRightFolders,
    Suffixes,
    Middlebury,
}

impl Layout {
    fn describe(self) -> &'static str {
        match self {
            Layout::LeftRightFolders => "left/ and right/",
            Layout::Suffixes => "NAME_left / NAME_right",
            Layout::Middlebury => "Middlebury im0 / im1",
        }
    }
}

fn is_image(p: &Path) -> bool {
    p.is_file()
        && p.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn entries(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut out = Vec::new();
    for entry in rd {
        out.push(entry.map_err(|e| DataError::io(dir, e))?.path());
    }
    out.sort();
    Ok(out)
}

/// The file `dir/STEM.EXT` for the first of `exts` that exists.
fn with_stem(dir: &Path, stem: &str, exts: &[&str]) -> Option<PathBuf> {
    exts.iter()
        .flat_map(|e| [e.to_string(), e.to_uppercase()])
        .map(|e| dir.join(format!("{stem}.{e}")))
        .find(|p| p.is_file())
}

const DISP_EXTENSIONS: [&str; 2] = ["pfm", "png"];

fn ground_truth(
    disp_dir: &Option<PathBuf>,
    name: &str,
    left: &Path,
) -> Result<Option<PathBuf>, DataError> {
    let Some(d) = disp_dir else { return Ok(None) };
    with_stem(d, name, &DISP_EXTENSIONS)
        .map(Some)
        .ok_or_else(|| DataError::MissingFile {
            path: d.join(format!("{name}.pfm")),
            what: format!(
                "ground truth for {} ({name}.pfm or {name}.png: the folder disp/ exists, so every pair needs one)",
                left.display()
            ),
        })
}

/// `left/` + `right/`, matched by stem both ways.
fn left_right_folders(dir: &Path) -> Result<Vec<PairFiles>, DataError> {
    let (ldir, rdir) = (dir.join("left"), dir.join("right"));
    let lefts: Vec<PathBuf> = entries(&ldir)?
        .into_iter()
        .filter(|p| is_image(p))
        .collect();
    let rights: Vec<PathBuf> = entries(&rdir)?
        .into_iter()
        .filter(|p| is_image(p))
        .collect();
    let left_stems: BTreeSet<String> = lefts.iter().map(|p| stem(p)).collect();
    if let Some(r) = rights.iter().find(|r| !left_stems.contains(&stem(r))) {
        return Err(DataError::Invalid(format!(
            "{}: right image has no matching left image (expected {}/{}.png or .jpg)",
            r.display(),
            ldir.display(),
            stem(r)
        )));
    }
    let disp_dir = Some(dir.join("disp")).filter(|d| d.is_dir());
    lefts
        .into_iter()
        .map(|left| {
            let name = stem(&left);
            matched(name.clone(), left, &rdir, &name, &disp_dir)
        })
        .collect()
}

/// The pair of `left` named `name`: its right image (`right_stem` in
/// `right_dir`, any image extension) and its ground truth, if any.
fn matched(
    name: String,
    left: PathBuf,
    right_dir: &Path,
    right_stem: &str,
    disp_dir: &Option<PathBuf>,
) -> Result<PairFiles, DataError> {
    let right = with_stem(right_dir, right_stem, &IMAGE_EXTENSIONS).ok_or_else(|| {
        DataError::MissingPair {
            left: left.clone(),
            right: right_dir.join(format!("{right_stem}.{{png,jpg,jpeg}}")),
        }
    })?;
    let disp = ground_truth(disp_dir, &name, &left)?;
    Ok(PairFiles {
        name,
        scale: 1.0,
        left,
        right,
        disp,
    })
}

/// `NAME_left.EXT` + `NAME_right.EXT` in one folder, matched both ways.
fn suffixes(dir: &Path, files: &[PathBuf]) -> Result<Vec<PairFiles>, DataError> {
    let named = |suffix: &str| -> Vec<(String, PathBuf)> {
        files
            .iter()
            .filter(|p| is_image(p))
            .filter_map(|p| {
                stem(p)
                    .strip_suffix(suffix)
                    .map(|n| (n.to_string(), p.clone()))
            })
            .collect()
    };
    let (lefts, rights) = (named("_left"), named("_right"));
    let left_names: BTreeSet<&String> = lefts.iter().map(|(n, _)| n).collect();
    if let Some((n, r)) = rights.iter().find(|(n, _)| !left_names.contains(n)) {
        return Err(DataError::Invalid(format!(
            "{}: right image has no matching left image (expected {n}_left.png or .jpg beside it)",
            r.display()
        )));
    }
    let disp_dir = Some(dir.join("disp")).filter(|d| d.is_dir());
    lefts
        .into_iter()
        .map(|(name, left)| {
            let right_stem = format!("{name}_right");
            matched(name, left, dir, &right_stem, &disp_dir)
        })
        .collect()
}

/// One Middlebury scene folder, if it holds `im0` or `im1`.
fn middlebury_scene(scene: &Path, name: String) -> Result<Option<PairFiles>, DataError> {
    let im0 = with_stem(scene, "im0", &IMAGE_EXTENSIONS);
    let im1 = with_stem(scene, "im1", &IMAGE_EXTENSIONS);
    match (im0, im1) {
        (None, None) => Ok(None),
        (Some(left), None) => Err(DataError::MissingPair {
            left,
            right: scene.join("im1.{png,jpg,jpeg}"),
        }),
        (None, Some(right)) => Err(DataError::Invalid(format!(
            "{}: right image has no matching left image (expected im0.png or im0.jpg beside it)",
            right.display()
        ))),
        (Some(left), Some(right)) => {
            let disp = ["disp0", "disp0GT"]
                .iter()
                .find_map(|s| with_stem(scene, s, &DISP_EXTENSIONS));
            Ok(Some(PairFiles {
                name,
                scale: 1.0,
                left,
                right,
                disp,
            }))
        }
    }
}

fn middlebury(dir: &Path, files: &[PathBuf]) -> Result<Vec<PairFiles>, DataError> {
    if let Some(p) = middlebury_scene(dir, stem(dir))? {
        return Ok(vec![p]);
    }
    let mut pairs = Vec::new();
    for sub in files.iter().filter(|p| p.is_dir()) {
        if let Some(p) = middlebury_scene(sub, stem(sub))? {
            pairs.push(p);
        }
    }
    Ok(pairs)
}

/// Finds the pairs of `dir` in the first layout it has.
fn find_pairs(dir: &Path) -> Result<(Layout, Vec<PairFiles>), DataError> {
    if !dir.is_dir() {
        return Err(DataError::MissingDir {
            path: dir.to_path_buf(),
            what: "folder of stereo pairs".into(),
        });
    }
    let files = entries(dir)?;
    let (layout, pairs) = if dir.join("left").is_dir() && dir.join("right").is_dir() {
        (Layout::LeftRightFolders, left_right_folders(dir)?)
    } else if files
        .iter()
        .any(|p| is_image(p) && (stem(p).ends_with("_left") || stem(p).ends_with("_right")))
    {
        (Layout::Suffixes, suffixes(dir, &files)?)
    } else {
        (Layout::Middlebury, middlebury(dir, &files)?)
    };
    if pairs.is_empty() {
        return Err(DataError::Invalid(format!(
            "{}: no stereo pairs found (expected left/ and right/ folders, NAME_left and \
             NAME_right files, or Middlebury scenes with im0 and im1; PNG or JPEG)",
            dir.display()
        )));
    }
    Ok((layout, pairs))
}

/// The sizes of a pair's files must agree (read from their headers).
fn check_sizes(p: &PairFiles) -> Result<(), DataError> {
    let others = std::iter::once(&p.right)
        .chain(&p.disp)
        .map(|o| Ok((o, dimensions(o)?)))
        .collect::<Result<Vec<_>, DataError>>()?;
    same_size(&p.left, dimensions(&p.left)?, others)
}

/// Each of `others` (a file of the pair and its width and height) must
/// have the size of the left image `left`, `(w, h)`; the first that has
/// not is named.
fn same_size<'a>(
    left: &Path,
    (w, h): (usize, usize),
    others: impl IntoIterator<Item = (&'a PathBuf, (usize, usize))>,
) -> Result<(), DataError> {
    match others.into_iter().find(|(_, size)| *size != (w, h)) {
        Some((path, (ow, oh))) => Err(DataError::SizeMismatch {
            path: path.clone(),
            found_w: ow,
            found_h: oh,
            reference: left.to_path_buf(),
            ref_w: w,
            ref_h: h,
        }),
        None => Ok(()),
    }
}

/// A folder of a user's stereo pairs.
#[derive(Debug, Clone)]
pub struct PairsDataset {
    pairs: Vec<PairFiles>,
    disp_scale: Option<f64>,
    source: String,
}

impl PairsDataset {
    /// Opens `src.dir`, checks every pair (see the module's doc), and keeps
    /// the pairs of `split`.
    pub fn open(src: &PairsSource, split: Split) -> Result<PairsDataset, DataError> {
        if !(src.scale.is_finite() && src.scale > 0.0) {
            return Err(DataError::Invalid(format!(
                "--scale {}: must be a positive number (0.5: half the size)",
                src.scale
            )));
        }
        if let Some(s) = src
            .crop_scales
            .iter()
            .find(|s| !(s.is_finite() && **s > 0.0))
        {
            return Err(DataError::Invalid(format!(
                "--crop-scales {s}: each must be a positive number (1: the pairs' size)"
            )));
        }
        if let Some(s) = src.disp_scale.filter(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(DataError::Invalid(format!(
                "--disp-scale {s}: must be a positive number"
            )));
        }
        let (layout, all) = find_pairs(&src.dir)?;
        for p in &all {
            check_sizes(p)?;
            if let Some(d) = &p.disp {
                check_disparity_depth(d, src.disp_scale)?;
            }
        }
        let n = all.len();
        let names: BTreeSet<&str> = all.iter().map(|p| p.name.as_str()).collect();
        if let Some(v) = src.val.iter().find(|v| !names.contains(v.as_str())) {
            return Err(DataError::Invalid(format!(
                "--val {v}: no such pair in {} (its pairs: {})",
                src.dir.display(),
                names.iter().copied().collect::<Vec<_>>().join(", ")
            )));
        }
        let (pairs, which): (Vec<PairFiles>, String) = if src.val.is_empty() {
            let r = split.range(n);
            let which = format!("pairs {}-{} of {n}", r.start + 1, r.end);
            (all[r].to_vec(), which)
        } else {
            let is_val = |p: &PairFiles| src.val.contains(&p.name);
            let keep: Vec<PairFiles> = all
                .into_iter()
                .filter(|p| match split {
                    Split::All => true,
                    Split::Train => !is_val(p),
                    Split::Val => is_val(p),
                })
                .collect();
            let which = format!(
                "{} of {n} pairs (validation: {})",
                keep.len(),
                src.val.join(", ")
            );
            (keep, which)
        };
        let mut at = if src.scale == 1.0 {
            String::new()
        } else {
            format!(", at scale {}", src.scale)
        };
        let mut pairs: Vec<PairFiles> = pairs
            .into_iter()
            .map(|p| PairFiles {
                scale: src.scale,
                ..p
            })
            .collect();
        if split == Split::Train && !src.crop_scales.is_empty() {
            pairs = src
                .crop_scales
                .iter()
                .flat_map(|&k| {
                    pairs.iter().map(move |p| PairFiles {
                        scale: p.scale * k,
                        ..p.clone()
                    })
                })
                .collect();
            let list: Vec<String> = src.crop_scales.iter().map(|k| k.to_string()).collect();
            at.push_str(&format!(", each pair at crop scales {}", list.join(", ")));
        }
        let source = format!(
            "pairs ({}) in {}: {which} (split {}){at}",
            layout.describe(),
            src.dir.display(),
            split.name()
        );
        Ok(PairsDataset {
            pairs,
            disp_scale: src.disp_scale,
            source,
        })
    }
}

impl Dataset for PairsDataset {
    fn len(&self) -> usize {
        self.pairs.len()
    }

    fn get(&self, i: usize) -> Result<StereoSample, DataError> {
        let f = self.pairs.get(i).ok_or(DataError::Index {
            index: i,
            len: self.pairs.len(),
        })?;
        let mut left = read_color(&f.left)?;
        let mut right = read_color(&f.right)?;
        let mut disp = f
            .disp
            .as_ref()
            .map(|p| read_disparity_file(p, self.disp_scale))
            .transpose()?;
        // The headers agreed when the folder was opened; the files may have
        // changed since.
        let (w, h) = (left.width, left.height);
        let sizes = std::iter::once((&f.right, (right.width, right.height))).chain(
            disp.as_ref()
                .zip(f.disp.as_ref())
                .map(|(d, p)| (p, (d.width, d.height))),
        );
        same_size(&f.left, (w, h), sizes)?;
        if f.scale != 1.0 {
            let (nw, nh) = scaled_size(w, h, f.scale);
            left = resize_area(&left, 3, nw, nh);
            right = resize_area(&right, 3, nw, nh);
            disp = disp.map(|d| resize_disparity(&d, nw, nh));
        }
        let (w, h) = (left.width, left.height);
        Ok(StereoSample {
            height: h,
            width: w,
            left: rgb8_to_chw(&left.data, h, w),
            right: rgb8_to_chw(&right.data, h, w),
            disp_occ: disp.map(|d| d.data),
            disp_noc: None,
            labels: None,
            name: f.name.clone(),
        })
    }

    fn has_disparity(&self) -> bool {
        self.pairs.iter().any(|p| p.disp.is_some())
    }

    fn has_labels(&self) -> bool {
        false
    }

    fn name(&self, i: usize) -> String {
        self.pairs
            .get(i)
            .map(|p| p.name.clone())
            .unwrap_or_default()
    }

    fn source(&self) -> String {
        self.source.clone()
    }
}

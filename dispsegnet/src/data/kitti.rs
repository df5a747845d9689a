//! KITTI 2015 layout reader: `image_2/` (left), `image_3/` (right), optional
//! `disp_occ_0/`, `disp_noc_0/` (uint16, d = value/256, 0 = no ground truth)
//! and `semantic/` (uint8 Cityscapes label ids), optional `calib.txt`
//! (written by the generator: `focal`, `baseline`, `cx`, `cy`).
//!
//! `open` takes either the folder holding `image_2` or its parent (the one
//! holding `training/`). When `image_2` holds `*_10.png` files (KITTI's
//! reference frames) only those are read, the `_11` frames being skipped;
//! otherwise every `.png` is. A folder with only `image_2` and `image_3` is a
//! valid unlabelled set.

use std::path::{Path, PathBuf};

use super::labels::map_label_ids;
use super::png_io::{read_disparity, read_gray8, read_rgb8, Image};
use super::{rgb8_to_chw, DataError, Dataset, Split, StereoSample};

/// Pinhole stereo calibration: focal length and principal point in pixels,
/// baseline in metres. Disparity d ↔ depth Z = focal·baseline/d. `cx`, `cy`
/// are NaN when the file does not give them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calib {
    pub focal: f64,
    pub baseline: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Calib {
    /// Reads `key: value` lines (`focal`, `baseline`, optional `cx`, `cy`).
    pub fn read(path: &Path) -> Result<Calib, DataError> {
        let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
        let bad = |msg: String| DataError::BadCalib {
            path: path.to_path_buf(),
            msg,
        };
        let (mut focal, mut baseline, mut cx, mut cy) = (None, None, None, None);
        for (ln, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((k, v)) = line.split_once(':') else {
                return Err(bad(format!("line {}: expected 'key: value'", ln + 1)));
            };
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| bad(format!("line {}: '{}' is not a number", ln + 1, v.trim())))?;
            match k.trim() {
                "focal" => focal = Some(v),
                "baseline" => baseline = Some(v),
                "cx" => cx = Some(v),
                "cy" => cy = Some(v),
                _ => {}
            }
        }
        let focal = focal.ok_or_else(|| bad("no 'focal' line".into()))?;
        let baseline = baseline.ok_or_else(|| bad("no 'baseline' line".into()))?;
        if focal <= 0.0 || baseline <= 0.0 {
            return Err(bad("focal and baseline must be positive".into()));
        }
        Ok(Calib {
            focal,
            baseline,
            cx: cx.unwrap_or(f64::NAN),
            cy: cy.unwrap_or(f64::NAN),
        })
    }

    /// Writes the file `read` reads.
    pub fn write(&self, path: &Path, comment: &str) -> Result<(), DataError> {
        let mut s = String::new();
        for line in comment.lines() {
            s.push_str("# ");
            s.push_str(line);
            s.push('\n');
        }
        s.push_str(&format!(
            "focal: {}\nbaseline: {}\ncx: {}\ncy: {}\n",
            self.focal, self.baseline, self.cx, self.cy
        ));
        std::fs::write(path, s).map_err(|e| DataError::Write {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })
    }
}

/// The files of one pair.
#[derive(Debug, Clone)]
pub(crate) struct PairFiles {
    pub name: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub disp_occ: Option<PathBuf>,
    pub disp_noc: Option<PathBuf>,
    pub labels: Option<PathBuf>,
}

fn check_size<T>(
    img: &Image<T>,
    path: &Path,
    reference: &Path,
    w: usize,
    h: usize,
) -> Result<(), DataError> {
    if img.width != w || img.height != h {
        return Err(DataError::SizeMismatch {
            path: path.to_path_buf(),
            found_w: img.width,
            found_h: img.height,
            reference: reference.to_path_buf(),
            ref_w: w,
            ref_h: h,
        });
    }
    Ok(())
}

/// Reads one pair and its ground truth, checking every size against the left
/// image.
pub(crate) fn load_pair(f: &PairFiles) -> Result<StereoSample, DataError> {
    let left = read_rgb8(&f.left)?;
    let (w, h) = (left.width, left.height);
    let right = read_rgb8(&f.right)?;
    check_size(&right, &f.right, &f.left, w, h)?;
    let disp = |p: &Option<PathBuf>| -> Result<Option<Vec<f32>>, DataError> {
        match p {
            None => Ok(None),
            Some(p) => {
                let d = read_disparity(p)?;
                check_size(&d, p, &f.left, w, h)?;
                Ok(Some(d.data))
            }
        }
    };
    let disp_occ = disp(&f.disp_occ)?;
    let disp_noc = disp(&f.disp_noc)?;
    let labels = match &f.labels {
        None => None,
        Some(p) => {
            let l = read_gray8(p)?;
            check_size(&l, p, &f.left, w, h)?;
            Some(map_label_ids(&l.data, w, p)?)
        }
    };
    Ok(StereoSample {
        height: h,
        width: w,
        left: rgb8_to_chw(&left.data, h, w),
        right: rgb8_to_chw(&right.data, h, w),
        disp_occ,
        disp_noc,
        labels,
        name: f.name.clone(),
    })
}

/// Sorted `.png` files of a folder.
pub(crate) fn list_pngs(dir: &Path) -> Result<Vec<PathBuf>, DataError> {
    let rd = std::fs::read_dir(dir).map_err(|e| DataError::io(dir, e))?;
    let mut out = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| DataError::io(dir, e))?;
        let p = entry.path();
        let is_png = p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if is_png && p.is_file() {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// A KITTI-layout folder of stereo pairs.
#[derive(Debug, Clone)]
pub struct KittiDataset {
    dir: PathBuf,
    pairs: Vec<PairFiles>,
    source: String,
    has_disp: bool,
    has_labels: bool,
    calib: Option<Calib>,
}

impl KittiDataset {
    /// Opens a KITTI-layout folder; checks at once that every left image has
    /// its right image and, where a ground-truth folder exists, its
    /// ground-truth file.
    pub fn open(root: &Path, split: Split) -> Result<Self, DataError> {
        let dir = if root.join("image_2").is_dir() {
            root.to_path_buf()
        } else if root.join("training").join("image_2").is_dir() {
            root.join("training")
        } else if !root.is_dir() {
            return Err(DataError::MissingDir {
                path: root.to_path_buf(),
                what: "data set root".into(),
            });
        } else {
            return Err(DataError::MissingDir {
                path: root.join("image_2"),
                what: "KITTI left images (image_2, or training/image_2)".into(),
            });
        };
        let right_dir = dir.join("image_3");
        if !right_dir.is_dir() {
            return Err(DataError::MissingDir {
                path: right_dir,
                what: "KITTI right images (image_3)".into(),
            });
        }
        let mut lefts = list_pngs(&dir.join("image_2"))?;
        let ref_frames = |p: &PathBuf| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("_10.png"))
        };
        if lefts.iter().any(ref_frames) {
            lefts.retain(ref_frames);
        }
        if lefts.is_empty() {
            return Err(DataError::Empty {
                path: dir.join("image_2"),
            });
        }
        let opt_dir = |name: &str| {
            let p = dir.join(name);
            p.is_dir().then_some(p)
        };
        let occ_dir = opt_dir("disp_occ_0");
        let noc_dir = opt_dir("disp_noc_0");
        let sem_dir = opt_dir("semantic");
        let mut pairs = Vec::with_capacity(lefts.len());
        for left in lefts {
            let Some(file) = left.file_name().map(|f| f.to_os_string()) else {
                continue;
            };
            let name = left
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let right = right_dir.join(&file);
            if !right.is_file() {
                return Err(DataError::MissingPair { left, right });
            }
            let gt = |d: &Option<PathBuf>, what: &str| -> Result<Option<PathBuf>, DataError> {
                match d {
                    None => Ok(None),
                    Some(d) => {
                        let p = d.join(&file);
                        if p.is_file() {
                            Ok(Some(p))
                        } else {
                            Err(DataError::MissingFile {
                                path: p,
                                what: format!("{what} for {}", left.display()),
                            })
                        }
                    }
                }
            };
            pairs.push(PairFiles {
                disp_occ: gt(&occ_dir, "disparity ground truth (disp_occ_0)")?,
                disp_noc: gt(&noc_dir, "disparity ground truth (disp_noc_0)")?,
                labels: gt(&sem_dir, "semantic labels")?,
                name,
                left,
                right,
            });
        }
        let all = pairs.len();
        let range = split.range(all);
        let source = format!(
            "KITTI layout in {}: pairs {}-{} of {all} (split {})",
            dir.display(),
            range.start + 1,
            range.end,
            split.name()
        );
        let pairs: Vec<PairFiles> = pairs[range].to_vec();
        let calib_path = dir.join("calib.txt");
        let calib = if calib_path.is_file() {
            Some(Calib::read(&calib_path)?)
        } else {
            None
        };
        Ok(KittiDataset {
            dir,
            pairs,
            source,
            has_disp: occ_dir.is_some() || noc_dir.is_some(),
            has_labels: sem_dir.is_some(),
            calib,
        })
    }

    /// The folder holding `image_2`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Dataset for KittiDataset {
    fn len(&self) -> usize {
        self.pairs.len()
    }
    fn get(&self, i: usize) -> Result<StereoSample, DataError> {
        let f = self.pairs.get(i).ok_or(DataError::Index {
            index: i,
            len: self.pairs.len(),
        })?;
        load_pair(f)
    }
    fn has_disparity(&self) -> bool {
        self.has_disp
    }
    fn has_labels(&self) -> bool {
        self.has_labels
    }
    fn name(&self, i: usize) -> String {
        self.pairs
            .get(i)
            .map(|p| p.name.clone())
            .unwrap_or_default()
    }
    fn calib(&self) -> Option<Calib> {
        self.calib
    }
    fn source(&self) -> String {
        self.source.clone()
    }
}

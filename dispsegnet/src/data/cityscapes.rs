//! Cityscapes layout reader:
//! `leftImg8bit/<split>/<city>/<stem>_leftImg8bit.png`,
//! `rightImg8bit/<split>/<city>/<stem>_rightImg8bit.png`, optional
//! `gtFine/<split>/<city>/<stem>_gtFine_labelIds.png` (label ids mapped to the
//! 19 train ids, others to 255). Cityscapes' own disparity maps are not read
//! (they are not KITTI-encoded), so `has_disparity` is false.

use std::path::{Path, PathBuf};

use super::kitti::{list_pngs, load_pair, PairFiles};
use super::{DataError, Dataset, StereoSample};

const LEFT_SUFFIX: &str = "_leftImg8bit.png";

/// A Cityscapes split (`train`, `val`, `test`, ...).
#[derive(Debug, Clone)]
pub struct CityscapesDataset {
    pairs: Vec<PairFiles>,
    has_labels: bool,
    source: String,
}

impl CityscapesDataset {
    /// Opens `root/leftImg8bit/<split>` and its right images (required) and
    /// fine labels (optional: without `gtFine/<split>` the set is unlabelled;
    /// with it, every image needs its label file).
    pub fn open(root: &Path, split: &str) -> Result<Self, DataError> {
        CityscapesDataset::open_folders(root, &[split])
    }

    /// The pairs of several split folders (e.g. `train` and `val`), one
    /// after the other; labelled only where every folder has labels.
    pub fn open_folders(root: &Path, splits: &[&str]) -> Result<Self, DataError> {
        let parts = splits
            .iter()
            .map(|s| folder_pairs(root, s))
            .collect::<Result<Vec<_>, _>>()?;
        let has_labels = parts.iter().all(|(_, labelled)| *labelled);
        let pairs: Vec<PairFiles> = parts
            .into_iter()
            .flat_map(|(pairs, _)| pairs)
            .map(|p| {
                if has_labels {
                    p
                } else {
                    PairFiles { labels: None, ..p }
                }
            })
            .collect();
        let folders: Vec<String> = splits.iter().map(|s| format!("leftImg8bit/{s}")).collect();
        let source = format!(
            "Cityscapes {}: {}, {} pairs",
            root.display(),
            folders.join(" + "),
            pairs.len()
        );
        Ok(CityscapesDataset {
            pairs,
            has_labels,
            source,
        })
    }
}

/// The pairs of one split folder, and whether it has labels.
fn folder_pairs(root: &Path, split: &str) -> Result<(Vec<PairFiles>, bool), DataError> {
    let left_root = root.join("leftImg8bit").join(split);
    if !left_root.is_dir() {
        return Err(DataError::MissingDir {
            path: left_root,
            what: format!("Cityscapes left images (leftImg8bit/{split})"),
        });
    }
    let right_root = root.join("rightImg8bit").join(split);
    if !right_root.is_dir() {
        return Err(DataError::MissingDir {
            path: right_root,
            what: format!("Cityscapes right images (rightImg8bit/{split})"),
        });
    }
    let gt_root = root.join("gtFine").join(split);
    let has_labels = gt_root.is_dir();
    let mut cities: Vec<PathBuf> = std::fs::read_dir(&left_root)
        .map_err(|e| DataError::io(&left_root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    cities.sort();
    let mut pairs = Vec::new();
    for city_dir in cities {
        let Some(city) = city_dir.file_name().map(|c| c.to_os_string()) else {
            continue;
        };
        for left in list_pngs(&city_dir)? {
            let Some(fname) = left.file_name().and_then(|f| f.to_str()) else {
                continue;
            };
            let Some(stem) = fname.strip_suffix(LEFT_SUFFIX) else {
                continue;
            };
            let right = right_root
                .join(&city)
                .join(format!("{stem}_rightImg8bit.png"));
            if !right.is_file() {
                return Err(DataError::MissingPair { left, right });
            }
            let labels = if has_labels {
                let p = gt_root
                    .join(&city)
                    .join(format!("{stem}_gtFine_labelIds.png"));
                if !p.is_file() {
                    return Err(DataError::MissingFile {
                        path: p,
                        what: format!("fine labels for {}", left.display()),
                    });
                }
                Some(p)
            } else {
                None
            };
            pairs.push(PairFiles {
                name: stem.to_string(),
                left,
                right,
                disp_occ: None,
                disp_noc: None,
                labels,
            });
        }
    }
    if pairs.is_empty() {
        return Err(DataError::Empty { path: left_root });
    }
    Ok((pairs, has_labels))
}

impl Dataset for CityscapesDataset {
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
        false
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
    fn source(&self) -> String {
        self.source.clone()
    }
}

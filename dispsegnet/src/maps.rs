//! A pair's maps on disk: what `infer` writes for one pair, and what
//! `adapt` writes for every pair of a folder. Each pair's folder holds its
//! disparity (16-bit KITTI PNG, PFM and colour), its segmentation
//! (Cityscapes palette), an error map where ground truth is given, and a
//! PLY point cloud.

use std::path::Path;

use anyhow::{Context, Result};
use tensor::Tensor;

use crate::data::image_file::{resize_area, resize_bilinear, resize_nearest, scaled_size};
use crate::data::pfm::write_pfm;
use crate::data::png_io::Image;
use crate::data::{chw_to_rgb8, rgb8_to_chw, StereoSample};
use crate::evaluate::{model_dtype, predict, Prediction};
use crate::model::DispSegNet;
use crate::output::{
    write_disparity_color_png, write_disparity_png, write_error_map_png, write_point_cloud,
    write_segmentation_png, CloudSource, PlyFormat,
};

/// One stereo pair at its own size (8-bit RGB), with its ground truth if
/// any (H·W pixels of disparity, 0 where there is none).
pub struct Pair {
    /// The left image.
    pub left: Image<u8>,
    /// The right image, the same size.
    pub right: Image<u8>,
    /// The left view's ground-truth disparity.
    pub gt: Option<Vec<f32>>,
}

impl Pair {
    /// The pair of a data set's sample (its images back in 8 bits).
    pub fn of_sample(s: &StereoSample) -> Pair {
        let (w, h) = (s.width, s.height);
        let image = |chw: &[f32]| Image {
            width: w,
            height: h,
            data: chw_to_rgb8(chw, h, w),
        };
        Pair {
            left: image(&s.left),
            right: image(&s.right),
            gt: s.disp_occ.clone(),
        }
    }
}

/// How the maps of a pair are made.
#[derive(Clone, Debug)]
pub struct MapOptions {
    /// Post-process the disparity (SPEC §5) before writing it.
    pub postprocess: bool,
    /// Focal length in pixels, for the point cloud.
    pub focal: f64,
    /// Baseline in metres, for the point cloud.
    pub baseline: f64,
}

impl Default for MapOptions {
    /// No post-processing, KITTI's camera (721.5377 px, 0.54 m).
    fn default() -> MapOptions {
        MapOptions {
            postprocess: false,
            focal: 721.5377,
            baseline: 0.54,
        }
    }
}

/// The network's prediction of `pair` at `scale` of its size (area
/// averaging of the images; 1: as it is).
pub fn predict_pair(model: &DispSegNet, pair: &Pair, scale: f64) -> Prediction {
    let (w, h) = (pair.left.width, pair.left.height);
    let (nw, nh) = scaled_size(w, h, scale);
    let (left, right) = if (nw, nh) == (w, h) {
        (pair.left.clone(), pair.right.clone())
    } else {
        (
            resize_area(&pair.left, 3, nw, nh),
            resize_area(&pair.right, 3, nw, nh),
        )
    };
    let dtype = model_dtype(model);
    let to_tensor =
        |rgb: &[u8]| Tensor::from_vec(rgb8_to_chw(rgb, nh, nw), &[1, 3, nh, nw]).to_dtype(dtype);
    predict(model, &to_tensor(&left.data), &to_tensor(&right.data))
}

/// What [`write_maps`] wrote: the disparity at the pair's size, as in its
/// files, and the point cloud's size.
pub struct Written {
    /// H·W disparities of the pair's left view, in pixels of its size.
    pub disparity: Vec<f32>,
    /// Points in `points.ply`.
    pub points: usize,
}

/// Writes the maps of `pair` that `model` predicted (`pred`, from
/// [`predict_pair`] at any scale: its outputs are brought back to the
/// pair's size, disparities scaled alike) into the folder `out` (created
/// if missing): `disparity.png`, `disparity.pfm`, `disparity_color.png`,
/// `segmentation.png`, `error.png` where the pair has ground truth, and
/// `points.ply`.
pub fn write_maps(
    model: &DispSegNet,
    pair: &Pair,
    pred: &Prediction,
    opts: &MapOptions,
    out: &Path,
) -> Result<Written> {
    let (w, h) = (pair.left.width, pair.left.height);
    let (nw, nh) = (pred.width, pred.height);
    let disp = if opts.postprocess {
        pred.postprocessed()
    } else {
        pred.disp.clone()
    };
    let disp: Vec<f32> = disp.to_vec_f64().into_iter().map(|v| v as f32).collect();
    let mut classes = pred.classes();
    let disp = if (nw, nh) == (w, h) {
        disp
    } else {
        classes = resize_nearest(&classes, nw, nh, w, h);
        resize_bilinear(&disp, nw, nh, w, h, w as f32 / nw as f32)
    };
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let maxdisp = model.config().maxdisp as f32 * (w as f32 / nw as f32);
    write_disparity_png(&out.join("disparity.png"), &disp, w, h)?;
    write_pfm(&out.join("disparity.pfm"), &disp, w, h)?;
    write_disparity_color_png(&out.join("disparity_color.png"), &disp, w, h, Some(maxdisp))?;
    write_segmentation_png(&out.join("segmentation.png"), &classes, w, h)?;
    if let Some(gt) = &pair.gt {
        write_error_map_png(&out.join("error.png"), &disp, gt, None, w, h)?;
    }
    let cloud = CloudSource {
        width: w,
        height: h,
        disparity: &disp,
        rgb: &pair.left.data,
        classes: Some(&classes),
        focal: opts.focal,
        baseline: opts.baseline,
    };
    let points = write_point_cloud(
        &out.join("points.ply"),
        &cloud,
        PlyFormat::BinaryLittleEndian,
    )?;
    Ok(Written {
        disparity: disp,
        points,
    })
}

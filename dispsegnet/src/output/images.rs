//! PNG outputs: KITTI 16-bit disparity, KITTI false-colour disparity,
//! Cityscapes-palette segmentation and the KITTI log-colour error map.

use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};

use super::{check_len, not_written, write_file};
use crate::data::labels::{IGNORE, NUM_CLASSES, PALETTE};
use crate::Error;

/// Encodes in memory, then writes atomically, so that every I/O error is
/// reported and no reader sees half a file.
fn save_png(
    path: &Path,
    buf: &[u8],
    width: usize,
    height: usize,
    color: ExtendedColorType,
) -> Result<(), Error> {
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(buf, width as u32, height as u32, color)
        .map_err(|e| not_written(path, format!("cannot encode the PNG: {e}")))?;
    write_file(path, &bytes)
}

/// A usable disparity: finite and positive (0, negative, NaN: none).
#[inline]
fn valid(d: f32) -> Option<f32> {
    (d.is_finite() && d > 0.0).then_some(d)
}

/// Disparity in KITTI's format: 16-bit greyscale, value = round(d·256)
/// (at least 1, at most 65535); 0 where there is no disparity (d ≤ 0 or not
/// finite).
pub fn write_disparity_png(
    path: &Path,
    disp: &[f32],
    width: usize,
    height: usize,
) -> Result<(), Error> {
    check_len(path, "disparity", disp.len(), 1, width, height)?;
    let bytes: Vec<u8> = disp
        .iter()
        .map(|&d| valid(d).map_or(0, |d| (d * 256.0).round().clamp(1.0, 65535.0) as u16))
        .flat_map(u16::to_ne_bytes)
        .collect();
    save_png(path, &bytes, width, height, ExtendedColorType::L16)
}

/// The KITTI devkit's false-colour map (`writeFalseColors`): stops
/// (r, g, b, share of the range).
const FALSE_COLORS: [[f32; 4]; 8] = [
    [0.0, 0.0, 0.0, 114.0],
    [0.0, 0.0, 1.0, 185.0],
    [1.0, 0.0, 0.0, 114.0],
    [1.0, 0.0, 1.0, 174.0],
    [0.0, 1.0, 0.0, 114.0],
    [0.0, 1.0, 1.0, 185.0],
    [1.0, 1.0, 0.0, 114.0],
    [1.0, 1.0, 1.0, 0.0],
];

/// Colour of `t` in [0, 1]: black → blue → red → magenta → green → cyan →
/// yellow → white.
pub(crate) fn false_color(t: f32) -> [u8; 3] {
    let sum: f32 = FALSE_COLORS.iter().map(|m| m[3]).sum();
    let t = t.clamp(0.0, 1.0);
    let mut lo = 0.0;
    for i in 0..7 {
        let hi = lo + FALSE_COLORS[i][3] / sum;
        // The last stop closes the range (t = 1 is white).
        if t < hi || i == 6 {
            let w = 1.0 - (t - lo) * sum / FALSE_COLORS[i][3];
            let (a, b) = (FALSE_COLORS[i], FALSE_COLORS[i + 1]);
            return [0, 1, 2].map(|c| ((w * a[c] + (1.0 - w) * b[c]) * 255.0).round() as u8);
        }
        lo = hi;
    }
    [255, 255, 255]
}

/// Disparity as colours (KITTI devkit false colours, d / `max_disp`
/// clamped to [0, 1]; no disparity is black). `max_disp`: `None` = the
/// largest disparity of the map (at least 1); pass the model's maximum to
/// make maps of different frames comparable.
pub fn write_disparity_color_png(
    path: &Path,
    disp: &[f32],
    width: usize,
    height: usize,
    max_disp: Option<f32>,
) -> Result<(), Error> {
    check_len(path, "disparity", disp.len(), 1, width, height)?;
    let max = match max_disp {
        Some(m) if m.is_finite() && m > 0.0 => m,
        Some(m) => {
            return Err(not_written(
                path,
                format!("maximum disparity {m} must be positive"),
            ))
        }
        None => disp.iter().filter_map(|&d| valid(d)).fold(1.0f32, f32::max),
    };
    let rgb: Vec<u8> = disp
        .iter()
        .flat_map(|&d| valid(d).map_or([0, 0, 0], |d| false_color(d / max)))
        .collect();
    save_png(path, &rgb, width, height, ExtendedColorType::Rgb8)
}

/// Segmentation as a PNG in the Cityscapes palette: train ids 0..=18 in
/// their class colours, 255 (ignore / no class) black. Any other value is
/// refused.
pub fn write_segmentation_png(
    path: &Path,
    train_ids: &[u8],
    width: usize,
    height: usize,
) -> Result<(), Error> {
    check_len(path, "segmentation", train_ids.len(), 1, width, height)?;
    let mut rgb = Vec::with_capacity(3 * train_ids.len());
    for (i, &t) in train_ids.iter().enumerate() {
        if t == IGNORE {
            rgb.extend([0, 0, 0]);
        } else if (t as usize) < NUM_CLASSES {
            rgb.extend(PALETTE[t as usize]);
        } else {
            return Err(not_written(
                path,
                format!(
                    "value {t} at (x {}, y {}) is not a train id (0..=18, or 255)",
                    i % width,
                    i / width
                ),
            ));
        }
    }
    save_png(path, &rgb, width, height, ExtendedColorType::Rgb8)
}

/// The KITTI devkit's log colours (`LC` in `io_disp.h`): normalised error
/// range [lo, hi) and colour; 1 is the D1 threshold.
const LOG_COLORS: [(f32, f32, [u8; 3]); 10] = [
    (0.0, 0.0625, [49, 54, 149]),
    (0.0625, 0.125, [69, 117, 180]),
    (0.125, 0.25, [116, 173, 209]),
    (0.25, 0.5, [171, 217, 233]),
    (0.5, 1.0, [224, 243, 248]),
    (1.0, 2.0, [254, 224, 144]),
    (2.0, 4.0, [253, 174, 97]),
    (4.0, 8.0, [244, 109, 67]),
    (8.0, 16.0, [215, 48, 39]),
    (16.0, f32::INFINITY, [165, 0, 38]),
];

/// Colour of an error `err` against ground truth `gt`, as the KITTI devkit
/// draws it: normalised error min(err / 3, 20·err / gt), so that 1 is
/// where D1 starts counting a pixel as wrong (> 3 px and > 5 %); blue below,
/// yellow to red above.
fn error_color(err: f32, gt: f32) -> [u8; 3] {
    let n = (err / 3.0).min(20.0 * err / gt);
    LOG_COLORS
        .iter()
        .find(|(lo, hi, _)| n >= *lo && n < *hi)
        .map_or([165, 0, 38], |(_, _, c)| *c)
}

/// Error map of `disp` against ground truth, in the KITTI devkit's log
/// colours (see [`error_color`]). Pixels with ground truth in `gt_occ` are
/// coloured; those outside `gt_noc` (occluded in the right view), when it is
/// given, are drawn at half brightness; pixels without ground truth are
/// black. A pixel without predicted disparity counts as predicting 0. Unlike
/// the devkit, pixels are not dilated 3×3: each shows its own error.
pub fn write_error_map_png(
    path: &Path,
    disp: &[f32],
    gt_occ: &[f32],
    gt_noc: Option<&[f32]>,
    width: usize,
    height: usize,
) -> Result<(), Error> {
    check_len(path, "disparity", disp.len(), 1, width, height)?;
    check_len(path, "ground truth (occ)", gt_occ.len(), 1, width, height)?;
    if let Some(noc) = gt_noc {
        check_len(path, "ground truth (noc)", noc.len(), 1, width, height)?;
    }
    let mut rgb = Vec::with_capacity(3 * disp.len());
    for i in 0..disp.len() {
        let Some(gt) = valid(gt_occ[i]) else {
            rgb.extend([0, 0, 0]);
            continue;
        };
        let err = (valid(disp[i]).unwrap_or(0.0) - gt).abs();
        let mut c = error_color(err, gt);
        if gt_noc.is_some_and(|noc| valid(noc[i]).is_none()) {
            c = c.map(|v| v / 2);
        }
        rgb.extend(c);
    }
    save_png(path, &rgb, width, height, ExtendedColorType::Rgb8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn false_colors_follow_the_devkit_stops() {
        assert_eq!(false_color(0.0), [0, 0, 0]);
        assert_eq!(false_color(1.0), [255, 255, 255]);
        // The end of the first bin (114 of 1000) is pure blue.
        assert_eq!(false_color(114.0 / 1000.0), [0, 0, 255]);
        // Half-way through the second bin: between blue and red.
        assert_eq!(false_color((114.0 + 92.5) / 1000.0), [128, 0, 128]);
        assert_eq!(false_color(2.0), [255, 255, 255]);
    }

    #[test]
    fn error_colors_switch_at_the_d1_threshold() {
        // gt 100: 5 % is 5 px, so 3 px is not enough; n = min(err/3, err/5).
        assert_eq!(error_color(4.99, 100.0), [224, 243, 248]);
        assert_eq!(error_color(5.0, 100.0), [254, 224, 144]);
        // gt 20: 5 % is 1 px, the 3 px rule decides.
        assert_eq!(error_color(2.9, 20.0), [224, 243, 248]);
        assert_eq!(error_color(3.0, 20.0), [254, 224, 144]);
        assert_eq!(error_color(0.0, 20.0), [49, 54, 149]);
        assert_eq!(error_color(1000.0, 20.0), [165, 0, 38]);
    }
}

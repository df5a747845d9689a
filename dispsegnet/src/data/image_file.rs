//! A user's own image files: colour images as PNG or JPEG (told apart by
//! their first bytes, not their names), disparity maps as KITTI 16-bit PNG,
//! Middlebury PFM or 8-bit PNG with a scale, the size of any of them from
//! its header alone, and the resizing of `--scale` (area averaging for
//! images, as OpenCV's INTER_AREA; nearest neighbour for disparity, whose
//! values are scaled with the image).

use std::io::Read;
use std::path::Path;

use image::ImageFormat;

use super::pfm::{pfm_size, read_pfm_disparity};
use super::png_io::{read_gray16, read_gray8, read_rgb8, Image};
use super::DataError;

const PNG: &[u8] = b"\x89PNG";
const JPEG: &[u8] = &[0xff, 0xd8, 0xff];

/// The extensions read as colour images.
pub const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

fn first_bytes(path: &Path) -> Result<Vec<u8>, DataError> {
    first_bytes_n(path, 16)
}

/// The first `n` bytes of a file (fewer if it is shorter).
fn first_bytes_n(path: &Path, n: u64) -> Result<Vec<u8>, DataError> {
    let mut f = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut buf = Vec::with_capacity(n as usize);
    f.by_ref()
        .take(n)
        .read_to_end(&mut buf)
        .map_err(|e| DataError::io(path, e))?;
    Ok(buf)
}

fn not_an_image(path: &Path) -> DataError {
    DataError::Format {
        path: path.to_path_buf(),
        msg: "not a PNG or JPEG file".into(),
    }
}

/// Reads an 8-bit colour image, PNG or JPEG, as RGB (greyscale replicated,
/// alpha dropped).
pub fn read_color(path: &Path) -> Result<Image<u8>, DataError> {
    let head = first_bytes(path)?;
    if head.starts_with(PNG) {
        return read_rgb8(path);
    }
    if !head.starts_with(JPEG) {
        return Err(not_an_image(path));
    }
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let img = image::load_from_memory_with_format(&bytes, ImageFormat::Jpeg).map_err(|e| {
        DataError::Format {
            path: path.to_path_buf(),
            msg: format!("unreadable JPEG ({e})"),
        }
    })?;
    let rgb = img.to_rgb8();
    Ok(Image {
        width: rgb.width() as usize,
        height: rgb.height() as usize,
        data: rgb.into_raw(),
    })
}

/// Width and height of a PNG, JPEG or PFM file, from its header.
pub fn dimensions(path: &Path) -> Result<(usize, usize), DataError> {
    if is_pfm(path) {
        return pfm_size(path);
    }
    let head = first_bytes(path)?;
    let format = if head.starts_with(PNG) {
        ImageFormat::Png
    } else if head.starts_with(JPEG) {
        ImageFormat::Jpeg
    } else {
        return Err(not_an_image(path));
    };
    let mut reader = image::ImageReader::open(path).map_err(|e| DataError::io(path, e))?;
    reader.set_format(format);
    let (w, h) = reader.into_dimensions().map_err(|e| DataError::Format {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    Ok((w as usize, h as usize))
}

fn is_pfm(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("pfm"))
}

/// An 8-bit disparity map read without its scale.
fn needs_disp_scale(path: &Path) -> DataError {
    DataError::Invalid(format!(
        "{}: an 8-bit disparity map: give --disp-scale S, its value per pixel of \
         disparity (1 if the values are pixels; 16-bit maps are read as KITTI's, value/256)",
        path.display()
    ))
}

/// Refuses, from the file's header alone, a disparity map that
/// [`read_disparity_file`] would refuse for want of `scale_8bit`: an
/// 8-bit greyscale PNG without its scale.
pub fn check_disparity_depth(path: &Path, scale_8bit: Option<f64>) -> Result<(), DataError> {
    let head = first_bytes_n(path, 26)?;
    // The PNG signature, IHDR's length and name, width, height, then its
    // bit depth (byte 24) and colour type (byte 25; 0: greyscale).
    let eight_bit_grey =
        head.starts_with(PNG) && head.len() == 26 && head[24] == 8 && head[25] == 0;
    if eight_bit_grey && scale_8bit.is_none() {
        return Err(needs_disp_scale(path));
    }
    Ok(())
}

/// Reads a disparity map in pixels, 0 = no ground truth: a `.pfm` file
/// (Middlebury: +∞ unknown), a 16-bit PNG (KITTI: value / 256), or an 8-bit
/// PNG when `scale_8bit` gives its values per pixel of disparity (value /
/// scale; without it an 8-bit map is refused, naming `--disp-scale`).
pub fn read_disparity_file(path: &Path, scale_8bit: Option<f64>) -> Result<Image<f32>, DataError> {
    if is_pfm(path) {
        return read_pfm_disparity(path);
    }
    match read_gray16(path) {
        Ok(img) => Ok(Image {
            width: img.width,
            height: img.height,
            data: img.data.iter().map(|&v| v as f32 / 256.0).collect(),
        }),
        Err(DataError::WrongDepth { found, .. }) if found == "8-bit greyscale" => {
            let Some(scale) = scale_8bit else {
                return Err(needs_disp_scale(path));
            };
            let img = read_gray8(path)?;
            Ok(Image {
                width: img.width,
                height: img.height,
                data: img
                    .data
                    .iter()
                    .map(|&v| (v as f64 / scale) as f32)
                    .collect(),
            })
        }
        Err(e) => Err(e),
    }
}

/// The size of a `w × h` image scaled by `scale` (each side rounded, at
/// least 1).
pub fn scaled_size(w: usize, h: usize, scale: f64) -> (usize, usize) {
    let side = |v: usize| ((v as f64 * scale).round() as usize).max(1);
    (side(w), side(h))
}

/// Resizes interleaved `channels`-channel pixels to `nw × nh` by area
/// averaging: each output pixel is the mean of the input it covers,
/// partly covered pixels weighted by the part (OpenCV's INTER_AREA when
/// shrinking; bilinear-like when enlarging).
pub fn resize_area(img: &Image<u8>, channels: usize, nw: usize, nh: usize) -> Image<u8> {
    let (w, h) = (img.width, img.height);
    // For each output index, the input indices it overlaps and their weights.
    let spans = |n_in: usize, n_out: usize| -> Vec<Vec<(usize, f64)>> {
        let step = n_in as f64 / n_out as f64;
        (0..n_out)
            .map(|o| {
                let (a, b) = (o as f64 * step, (o + 1) as f64 * step);
                let mut v = Vec::new();
                let mut i = a.floor() as usize;
                while (i as f64) < b && i < n_in {
                    let wgt = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                    if wgt > 0.0 {
                        v.push((i, wgt / (b - a)));
                    }
                    i += 1;
                }
                v
            })
            .collect()
    };
    let (xs, ys) = (spans(w, nw), spans(h, nh));
    let mut out = vec![0u8; nw * nh * channels];
    let mut acc = vec![0.0f64; channels];
    for (oy, ylist) in ys.iter().enumerate() {
        for (ox, xlist) in xs.iter().enumerate() {
            acc.iter_mut().for_each(|a| *a = 0.0);
            for &(iy, wy) in ylist {
                for &(ix, wx) in xlist {
                    let base = (iy * w + ix) * channels;
                    for (c, a) in acc.iter_mut().enumerate() {
                        *a += wy * wx * img.data[base + c] as f64;
                    }
                }
            }
            let base = (oy * nw + ox) * channels;
            for (c, a) in acc.iter().enumerate() {
                out[base + c] = a.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Image {
        width: nw,
        height: nh,
        data: out,
    }
}

/// Resizes a disparity map to `nw × nh` by nearest neighbour, multiplying
/// its values by the horizontal scale (0, no ground truth, stays 0).
pub fn resize_disparity(d: &Image<f32>, nw: usize, nh: usize) -> Image<f32> {
    let (w, h) = (d.width, d.height);
    let factor = nw as f32 / w as f32;
    let mut out = vec![0.0f32; nw * nh];
    for oy in 0..nh {
        let iy = ((oy * h) / nh).min(h - 1);
        for ox in 0..nw {
            let ix = ((ox * w) / nw).min(w - 1);
            out[oy * nw + ox] = d.data[iy * w + ix] * factor;
        }
    }
    Image {
        width: nw,
        height: nh,
        data: out,
    }
}

/// Resizes a map (a disparity predicted at a smaller size, say) to
/// `nw × nh` by bilinear interpolation of pixel centres, multiplying the
/// values by `factor`.
pub fn resize_bilinear(
    v: &[f32],
    w: usize,
    h: usize,
    nw: usize,
    nh: usize,
    factor: f32,
) -> Vec<f32> {
    let coord = |o: usize, n_in: usize, n_out: usize| {
        let x = ((o as f64 + 0.5) * n_in as f64 / n_out as f64 - 0.5).clamp(0.0, (n_in - 1) as f64);
        let i = (x.floor() as usize).min(n_in - 1);
        (i, (i + 1).min(n_in - 1), (x - i as f64) as f32)
    };
    let xs: Vec<_> = (0..nw).map(|o| coord(o, w, nw)).collect();
    let mut out = Vec::with_capacity(nw * nh);
    for oy in 0..nh {
        let (y0, y1, fy) = coord(oy, h, nh);
        for &(x0, x1, fx) in &xs {
            let at = |y: usize, x: usize| v[y * w + x];
            let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
            let bottom = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
            out.push((top * (1.0 - fy) + bottom * fy) * factor);
        }
    }
    out
}

/// Resizes a map of labels to `nw × nh` by nearest neighbour.
pub fn resize_nearest<T: Copy>(v: &[T], w: usize, h: usize, nw: usize, nh: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(nw * nh);
    for oy in 0..nh {
        let iy = ((oy * h) / nh).min(h - 1);
        for ox in 0..nw {
            out.push(v[iy * w + ((ox * w) / nw).min(w - 1)]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_halving_averages_each_two_by_two_block() {
        let img = Image {
            width: 4,
            height: 2,
            data: vec![0, 10, 20, 30, 40, 50, 60, 70],
        };
        let out = resize_area(&img, 1, 2, 1);
        assert_eq!(out.data, vec![25, 45]);
        // A size that does not divide: 3 → 2 weighs the middle pixel half.
        let img = Image {
            width: 3,
            height: 1,
            data: vec![0, 90, 180],
        };
        assert_eq!(resize_area(&img, 1, 2, 1).data, vec![30, 150]);
        assert_eq!(scaled_size(641, 555, 0.5), (321, 278));
    }

    #[test]
    fn bilinear_upsampling_interpolates_and_scales() {
        // 2 → 4: centres at 0.25 and 0.75 of each input pixel's span.
        let out = resize_bilinear(&[0.0, 4.0], 2, 1, 4, 1, 2.0);
        assert_eq!(out, vec![0.0, 2.0, 6.0, 8.0]);
        assert_eq!(
            resize_bilinear(&[1.0, 2.0, 3.0, 4.0], 2, 2, 2, 2, 1.0),
            vec![1.0, 2.0, 3.0, 4.0]
        );
        assert_eq!(
            resize_nearest(&[1u8, 2], 2, 1, 4, 2),
            vec![1, 1, 2, 2, 1, 1, 2, 2]
        );
    }

    #[test]
    fn disparity_resizing_scales_the_values_and_keeps_unknowns() {
        let d = Image {
            width: 4,
            height: 2,
            data: vec![8.0, 0.0, 4.0, 2.0, 1.0, 1.0, 1.0, 1.0],
        };
        let out = resize_disparity(&d, 2, 1);
        assert_eq!(out.data, vec![4.0, 2.0]);
        let out = resize_disparity(&d, 4, 2);
        assert_eq!(out.data, d.data);
        let out = resize_disparity(&d, 8, 2);
        assert_eq!(&out.data[..4], &[16.0, 16.0, 0.0, 0.0]);
    }
}

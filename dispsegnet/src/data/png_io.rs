//! Strict PNG reading and fast PNG writing. Readers check the signature and
//! the pixel format, so that a JPEG renamed `.png`, a truncated file, or a
//! 16-bit image where an 8-bit one is expected (or the reverse) gives an
//! error naming the file.

use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageFormat};

use super::DataError;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

/// A decoded image: width, height and pixels (row-major, interleaved).
#[derive(Debug, Clone, PartialEq)]
pub struct Image<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

fn describe(img: &DynamicImage) -> String {
    match img {
        DynamicImage::ImageLuma8(_) => "8-bit greyscale".into(),
        DynamicImage::ImageLumaA8(_) => "8-bit greyscale+alpha".into(),
        DynamicImage::ImageRgb8(_) => "8-bit RGB".into(),
        DynamicImage::ImageRgba8(_) => "8-bit RGBA".into(),
        DynamicImage::ImageLuma16(_) => "16-bit greyscale".into(),
        DynamicImage::ImageLumaA16(_) => "16-bit greyscale+alpha".into(),
        DynamicImage::ImageRgb16(_) => "16-bit RGB".into(),
        DynamicImage::ImageRgba16(_) => "16-bit RGBA".into(),
        other => format!("{:?}", other.color()),
    }
}

fn decode(path: &Path) -> Result<DynamicImage, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    if bytes.len() < 8 || bytes[..8] != PNG_SIGNATURE {
        return Err(DataError::NotPng {
            path: path.to_path_buf(),
        });
    }
    image::load_from_memory_with_format(&bytes, ImageFormat::Png).map_err(|e| DataError::Decode {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })
}

fn wrong(path: &Path, expected: &'static str, img: &DynamicImage) -> DataError {
    DataError::WrongDepth {
        path: path.to_path_buf(),
        expected,
        found: describe(img),
    }
}

/// Reads an 8-bit colour image as RGB (greyscale is replicated, alpha
/// dropped). 16-bit images are refused.
pub fn read_rgb8(path: &Path) -> Result<Image<u8>, DataError> {
    let img = decode(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageRgb8(b) => b.into_raw(),
        DynamicImage::ImageRgba8(_)
        | DynamicImage::ImageLuma8(_)
        | DynamicImage::ImageLumaA8(_) => img.to_rgb8().into_raw(),
        other => return Err(wrong(path, "8-bit RGB", &other)),
    };
    Ok(Image {
        width: w,
        height: h,
        data,
    })
}

/// Reads an 8-bit single-channel image (label maps).
pub fn read_gray8(path: &Path) -> Result<Image<u8>, DataError> {
    let img = decode(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    match img {
        DynamicImage::ImageLuma8(b) => Ok(Image {
            width: w,
            height: h,
            data: b.into_raw(),
        }),
        other => Err(wrong(path, "8-bit greyscale", &other)),
    }
}

/// Reads a 16-bit single-channel image (KITTI disparity maps).
pub fn read_gray16(path: &Path) -> Result<Image<u16>, DataError> {
    let img = decode(path)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    match img {
        DynamicImage::ImageLuma16(b) => Ok(Image {
            width: w,
            height: h,
            data: b.into_raw(),
        }),
        other => Err(wrong(path, "16-bit greyscale", &other)),
    }
}

/// Reads a KITTI disparity PNG as pixels (value / 256; 0 = no ground truth).
pub fn read_disparity(path: &Path) -> Result<Image<f32>, DataError> {
    let img = read_gray16(path)?;
    Ok(Image {
        width: img.width,
        height: img.height,
        data: img.data.iter().map(|&v| v as f32 / 256.0).collect(),
    })
}

fn write(
    path: &Path,
    buf: &[u8],
    width: usize,
    height: usize,
    color: ExtendedColorType,
) -> Result<(), DataError> {
    let werr = |msg: String| DataError::Write {
        path: path.to_path_buf(),
        msg,
    };
    // Encoded in memory, then written, so that every I/O error is reported
    // (a buffered file writer would lose errors of its final flush).
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(buf, width as u32, height as u32, color)
        .map_err(|e| werr(e.to_string()))?;
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| werr(e.to_string()))?;
        }
    }
    std::fs::write(path, bytes).map_err(|e| werr(e.to_string()))
}

/// Writes interleaved 8-bit RGB.
pub fn write_rgb8(path: &Path, rgb: &[u8], width: usize, height: usize) -> Result<(), DataError> {
    if rgb.len() != width * height * 3 {
        return Err(DataError::Invalid(format!(
            "{}: RGB buffer of {} bytes for {width}x{height}",
            path.display(),
            rgb.len()
        )));
    }
    write(path, rgb, width, height, ExtendedColorType::Rgb8)
}

/// Writes 8-bit greyscale.
pub fn write_gray8(path: &Path, v: &[u8], width: usize, height: usize) -> Result<(), DataError> {
    if v.len() != width * height {
        return Err(DataError::Invalid(format!(
            "{}: buffer of {} bytes for {width}x{height}",
            path.display(),
            v.len()
        )));
    }
    write(path, v, width, height, ExtendedColorType::L8)
}

/// Writes 16-bit greyscale.
pub fn write_gray16(path: &Path, v: &[u16], width: usize, height: usize) -> Result<(), DataError> {
    if v.len() != width * height {
        return Err(DataError::Invalid(format!(
            "{}: buffer of {} values for {width}x{height}",
            path.display(),
            v.len()
        )));
    }
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
    write(path, &bytes, width, height, ExtendedColorType::L16)
}

/// Writes a disparity map (pixels) in KITTI's format: value = round(d·256),
/// 0 = no ground truth; values are clamped to the 16-bit range.
pub fn write_disparity(
    path: &Path,
    d: &[f32],
    width: usize,
    height: usize,
) -> Result<(), DataError> {
    let v: Vec<u16> = d
        .iter()
        .map(|&x| {
            if x.is_finite() && x > 0.0 {
                (x * 256.0).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    write_gray16(path, &v, width, height)
}

//! Point clouds: every pixel with disparity above [`MIN_DISPARITY`] becomes
//! a point of the left camera's frame (x right, y down, z forward, metres),
//! with its colour and class, written as PLY.
//!
//! A pixel (u, v) (pixel centres at integers) with disparity d lies at depth
//! Z = f·B/d and at X = (u − cx)·Z/f, Y = (v − cy)·Z/f, with the principal
//! point at the image centre, cx = (W − 1)/2, cy = (H − 1)/2.

use std::fmt::Write as _;
use std::path::Path;

use super::{check_len, not_written, write_file};
use crate::Error;

/// Pixels with disparity at or below this (far away, where depth is least
/// certain) are left out, as in the paper's 3-D models.
pub const MIN_DISPARITY: f32 = 5.0;

/// PLY encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    Ascii,
    BinaryLittleEndian,
}

/// What a point cloud is made from: one left view with its disparity.
#[derive(Debug, Clone, Copy)]
pub struct CloudSource<'a> {
    pub width: usize,
    pub height: usize,
    /// Disparity in pixels, `width × height`.
    pub disparity: &'a [f32],
    /// Colours, interleaved 8-bit RGB, `width × height × 3` (the left image;
    /// `data::chw_to_rgb8` turns a sample's image into this).
    pub rgb: &'a [u8],
    /// Train ids 0..=18 (255 = none), `width × height`; `None` writes 255.
    pub classes: Option<&'a [u8]>,
    /// Focal length in pixels.
    pub focal: f64,
    /// Baseline in metres.
    pub baseline: f64,
}

struct Point {
    xyz: [f32; 3],
    rgb: [u8; 3],
    class: u8,
}

impl CloudSource<'_> {
    fn check(&self, path: &Path) -> Result<(), Error> {
        let (w, h) = (self.width, self.height);
        check_len(path, "disparity", self.disparity.len(), 1, w, h)?;
        check_len(path, "colour image", self.rgb.len(), 3, w, h)?;
        if let Some(c) = self.classes {
            check_len(path, "class map", c.len(), 1, w, h)?;
        }
        for (what, v) in [("focal length", self.focal), ("baseline", self.baseline)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(not_written(path, format!("{what} {v} must be positive")));
            }
        }
        Ok(())
    }

    fn points(&self) -> Vec<Point> {
        let (w, h) = (self.width, self.height);
        let (cx, cy) = ((w as f64 - 1.0) * 0.5, (h as f64 - 1.0) * 0.5);
        let fb = self.focal * self.baseline;
        let mut out = Vec::new();
        for (i, &d) in self.disparity.iter().enumerate() {
            // NaN fails the comparison and is left out too.
            if !(d > MIN_DISPARITY && d.is_finite()) {
                continue;
            }
            let z = fb / d as f64;
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            out.push(Point {
                xyz: [
                    ((u - cx) * z / self.focal) as f32,
                    ((v - cy) * z / self.focal) as f32,
                    z as f32,
                ],
                rgb: [self.rgb[3 * i], self.rgb[3 * i + 1], self.rgb[3 * i + 2]],
                class: self.classes.map_or(255, |c| c[i]),
            });
        }
        out
    }
}

fn header(format: PlyFormat, n: usize, src: &CloudSource) -> String {
    let fmt = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::BinaryLittleEndian => "binary_little_endian",
    };
    let mut s = String::new();
    let _ = write!(
        s,
        "ply\nformat {fmt} 1.0\n\
         comment dispsegnet: left camera frame, x right, y down, z forward, metres\n\
         comment focal {} px, baseline {} m, principal point at the image centre, disparity > {MIN_DISPARITY}\n\
         comment class: Cityscapes train id, 255 = none\n\
         element vertex {n}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property uchar class\nend_header\n",
        src.focal, src.baseline
    );
    s
}

/// Writes the point cloud of `src` to `path`; returns the number of points.
pub fn write_point_cloud(
    path: &Path,
    src: &CloudSource,
    format: PlyFormat,
) -> Result<usize, Error> {
    src.check(path)?;
    let points = src.points();
    let mut bytes = header(format, points.len(), src).into_bytes();
    match format {
        PlyFormat::Ascii => {
            let mut s = String::new();
            for p in &points {
                let _ = writeln!(
                    s,
                    "{} {} {} {} {} {} {}",
                    p.xyz[0], p.xyz[1], p.xyz[2], p.rgb[0], p.rgb[1], p.rgb[2], p.class
                );
            }
            bytes.extend(s.into_bytes());
        }
        PlyFormat::BinaryLittleEndian => {
            bytes.reserve(points.len() * 16);
            for p in &points {
                for c in p.xyz {
                    bytes.extend(c.to_le_bytes());
                }
                bytes.extend(p.rgb);
                bytes.push(p.class);
            }
        }
    }
    write_file(path, &bytes)?;
    Ok(points.len())
}

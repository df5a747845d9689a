//! What the user-facing programs write (SPEC §5): disparity as a KITTI
//! 16-bit PNG and as a colour-mapped PNG, segmentation in the Cityscapes
//! palette, an error map against ground truth, and a PLY point cloud.
//!
//! Every function takes plain slices (row-major, `width × height`) and the
//! path to write, creates missing parent folders, writes the file
//! atomically, and returns an error that names the file: buffers of the
//! wrong size or values that cannot be drawn are refused before anything is
//! written ([`Error::NotWritten`]); a file system that refuses gives
//! [`Error::Write`].

mod images;
mod ply;

use std::path::Path;

use crate::Error;

pub use images::{
    write_disparity_color_png, write_disparity_png, write_error_map_png, write_segmentation_png,
};
pub use ply::{write_point_cloud, CloudSource, PlyFormat, MIN_DISPARITY};

pub(crate) use images::false_color;

/// The inputs cannot make the file at `path` ([`Error::NotWritten`]).
fn not_written(path: &Path, msg: String) -> Error {
    Error::NotWritten {
        path: path.to_path_buf(),
        msg,
    }
}

/// Checks that a buffer holds `per_pixel` values for each of the
/// `width × height` pixels.
fn check_len(
    path: &Path,
    what: &str,
    len: usize,
    per_pixel: usize,
    width: usize,
    height: usize,
) -> Result<(), Error> {
    let expected = width * height * per_pixel;
    if len != expected {
        return Err(not_written(
            path,
            format!("{what} has {len} values, expected {expected} for {width}x{height} (WxH)"),
        ));
    }
    if width == 0 || height == 0 {
        return Err(not_written(path, format!("empty image ({width}x{height})")));
    }
    Ok(())
}

/// Creates the parent folder of `path`, then writes `bytes` to it
/// atomically (a reader never sees half a file, and a failed write leaves
/// an earlier file whole).
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| {
            Error::Write(std::io::Error::new(
                e.kind(),
                format!(
                    "{}: cannot write: creating the folder {}: {e}",
                    path.display(),
                    dir.display()
                ),
            ))
        })?;
    }
    layers::write_atomic(path, bytes).map_err(Error::Write)
}

//! Portable float maps (PFM), the format of Middlebury's ground truth and of
//! many stereo tools' output: a text header `Pf` (one channel) or `PF`
//! (three), `W H`, then a scale whose sign gives the byte order (negative:
//! little-endian), then W·H·channels 32-bit floats, rows **bottom to top**.
//!
//! [`read_pfm`] returns rows top to bottom, as every other reader here does;
//! [`write_pfm`] writes a one-channel little-endian map. Middlebury marks
//! pixels without ground truth with +∞; [`read_pfm_disparity`] turns every
//! value that is not a finite positive number into 0, this crate's "no
//! ground truth".

use std::path::Path;

use super::png_io::Image;
use super::DataError;

fn bad(path: &Path, msg: impl Into<String>) -> DataError {
    DataError::Format {
        path: path.to_path_buf(),
        msg: format!("PFM: {}", msg.into()),
    }
}

/// Splits the three header tokens (type, `W H`, scale) off the bytes; the
/// data starts after the single whitespace byte that ends the scale.
fn header(bytes: &[u8], path: &Path) -> Result<(Vec<String>, usize), DataError> {
    let mut tokens = Vec::new();
    let mut i = 0;
    while tokens.len() < 4 {
        while i < bytes.len() && bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        let start = i;
        while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
            // A header is short ASCII text; anything else is not a PFM.
            if !bytes[i].is_ascii_graphic() || i - start > 32 {
                return Err(bad(
                    path,
                    "not a PFM header (expected 'Pf' or 'PF', W H, scale)",
                ));
            }
            i += 1;
        }
        if start == i {
            return Err(bad(
                path,
                "header ends early (expected 'Pf' or 'PF', W H, scale)",
            ));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..i]).into_owned());
    }
    // One whitespace byte separates the scale from the data.
    if i >= bytes.len() {
        return Err(bad(path, "no data after the header"));
    }
    Ok((tokens, i + 1))
}

/// What a PFM header says: channels (1 or 3), width, height, the scale
/// (its sign the byte order) and where the data starts.
struct Header {
    channels: usize,
    width: usize,
    height: usize,
    scale: f32,
    data_start: usize,
}

/// The header at the start of `bytes`, checked.
fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, DataError> {
    let (t, data_start) = header(bytes, path)?;
    let channels = match t[0].as_str() {
        "Pf" => 1,
        "PF" => 3,
        other => {
            return Err(bad(
                path,
                format!("type '{other}' (expected 'Pf', one channel, or 'PF', three)"),
            ))
        }
    };
    let dim = |s: &str, what: &str| -> Result<usize, DataError> {
        match s.parse::<usize>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(bad(
                path,
                format!("{what} '{s}' is not a positive whole number"),
            )),
        }
    };
    let (width, height) = (dim(&t[1], "width")?, dim(&t[2], "height")?);
    let scale: f32 = t[3]
        .parse()
        .ok()
        .filter(|s: &f32| s.is_finite() && *s != 0.0)
        .ok_or_else(|| bad(path, format!("scale '{}' is not a non-zero number", t[3])))?;
    Ok(Header {
        channels,
        width,
        height,
        scale,
        data_start,
    })
}

/// Width and height of a PFM file, from its header alone.
pub fn pfm_size(path: &Path) -> Result<(usize, usize), DataError> {
    use std::io::Read;
    // The header's four tokens are at most 33 bytes each.
    let mut head = Vec::with_capacity(256);
    std::fs::File::open(path)
        .and_then(|f| f.take(256).read_to_end(&mut head))
        .map_err(|e| DataError::io(path, e))?;
    let h = parse_header(&head, path)?;
    Ok((h.width, h.height))
}

/// Reads a PFM file: width, height and `channels` (1 or 3) floats per
/// pixel, interleaved, rows top to bottom.
pub fn read_pfm(path: &Path) -> Result<(Image<f32>, usize), DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let Header {
        channels,
        width: w,
        height: h,
        scale,
        data_start,
    } = parse_header(&bytes, path)?;
    let n = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(channels))
        .ok_or_else(|| bad(path, format!("size {w}x{h} is too large")))?;
    let data = &bytes[data_start..];
    if data.len() != 4 * n {
        return Err(bad(
            path,
            format!(
                "{} bytes of data for {w}x{h}x{channels} floats (expected {})",
                data.len(),
                4 * n
            ),
        ));
    }
    let little = scale < 0.0;
    let mut out = vec![0.0f32; n];
    let row = w * channels;
    for (k, chunk) in data.chunks_exact(4).enumerate() {
        let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
        let v = if little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        // File row k / row is image row h - 1 - k / row.
        let (y, x) = (k / row, k % row);
        out[(h - 1 - y) * row + x] = v;
    }
    Ok((
        Image {
            width: w,
            height: h,
            data: out,
        },
        channels,
    ))
}

/// Reads a one-channel PFM disparity map in pixels; +∞, NaN and values
/// ≤ 0 (Middlebury's "unknown") become 0, "no ground truth".
pub fn read_pfm_disparity(path: &Path) -> Result<Image<f32>, DataError> {
    let (mut img, channels) = read_pfm(path)?;
    if channels != 1 {
        return Err(DataError::WrongDepth {
            path: path.to_path_buf(),
            expected: "one-channel PFM (Pf) disparity",
            found: "three-channel PFM (PF)".into(),
        });
    }
    for v in &mut img.data {
        if !(v.is_finite() && *v > 0.0) {
            *v = 0.0;
        }
    }
    Ok(img)
}

/// Writes a one-channel little-endian PFM (`Pf`, scale −1), rows bottom to
/// top as the format wants; values as given (+∞ is Middlebury's unknown).
pub fn write_pfm(path: &Path, v: &[f32], width: usize, height: usize) -> Result<(), DataError> {
    if v.len() != width * height || width == 0 || height == 0 {
        return Err(DataError::Invalid(format!(
            "{}: PFM of {} values for {width}x{height}",
            path.display(),
            v.len()
        )));
    }
    let mut bytes = format!("Pf\n{width} {height}\n-1\n").into_bytes();
    bytes.reserve(4 * v.len());
    for row in v.chunks_exact(width).rev() {
        for x in row {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    layers::write_atomic(path, &bytes).map_err(|e| DataError::Write {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("dispsegnet-pfm-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn round_trip_keeps_every_value_and_the_row_order() {
        let d = scratch("round");
        let p = d.join("a.pfm");
        let v: Vec<f32> = vec![1.5, 2.0, f32::INFINITY, 0.25, -3.0, 7.0];
        write_pfm(&p, &v, 3, 2).unwrap();
        let (img, c) = read_pfm(&p).unwrap();
        assert_eq!((img.width, img.height, c), (3, 2, 1));
        assert_eq!(img.data, v);
        // The file stores the bottom row first.
        let bytes = std::fs::read(&p).unwrap();
        let data = &bytes[bytes.len() - 24..];
        assert_eq!(f32::from_le_bytes(data[..4].try_into().unwrap()), 0.25);
        let disp = read_pfm_disparity(&p).unwrap();
        assert_eq!(disp.data, vec![1.5, 2.0, 0.0, 0.25, 0.0, 7.0]);
    }

    #[test]
    fn the_size_comes_from_the_header_alone() {
        // A header of a 3000×2000 map with 8 bytes of its 24 MB of data:
        // the size reads, the map does not.
        let d = scratch("size");
        let p = d.join("big.pfm");
        std::fs::write(&p, b"Pf\n3000 2000\n-1.0\n\0\0\0\0\0\0\0\0").unwrap();
        assert_eq!(pfm_size(&p).unwrap(), (3000, 2000));
        assert!(read_pfm(&p).is_err());
        let bad = d.join("bad.pfm");
        std::fs::write(&bad, b"Pf\n3000 0\n-1.0\n\0").unwrap();
        assert!(pfm_size(&bad)
            .unwrap_err()
            .to_string()
            .contains("height '0'"));
    }

    #[test]
    fn big_endian_and_three_channels_read() {
        let d = scratch("be");
        let p = d.join("b.pfm");
        let mut bytes = b"PF\n1 2\n1.0\n".to_vec();
        for x in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
            bytes.extend_from_slice(&x.to_be_bytes());
        }
        std::fs::write(&p, bytes).unwrap();
        let (img, c) = read_pfm(&p).unwrap();
        assert_eq!(c, 3);
        assert_eq!(img.data, vec![4.0, 5.0, 6.0, 1.0, 2.0, 3.0]);
        let e = read_pfm_disparity(&p).unwrap_err().to_string();
        assert!(e.contains("b.pfm") && e.contains("one-channel"), "{e}");
    }

    #[test]
    fn bad_files_name_the_file_and_the_problem() {
        let d = scratch("bad");
        let cases: [(&str, &[u8], &str); 7] = [
            ("png.pfm", b"\x89PNG\r\n\x1a\n....", "not a PFM header"),
            ("type.pfm", b"P6\n1 1\n-1\n\0\0\0\0", "type 'P6'"),
            ("short.pfm", b"Pf\n2 2\n-1\n\0\0\0\0", "4 bytes of data"),
            ("head.pfm", b"Pf\n2", "header ends early"),
            ("width.pfm", b"Pf\n0 2\n-1\n", "width '0'"),
            ("scale.pfm", b"Pf\n1 1\nzero\n\0\0\0\0", "scale 'zero'"),
            ("empty.pfm", b"", "header ends early"),
        ];
        for (name, bytes, needle) in cases {
            let p = d.join(name);
            std::fs::write(&p, bytes).unwrap();
            let e = read_pfm(&p).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(needle), "{name}: {e}");
        }
        let e = read_pfm(&d.join("missing.pfm")).unwrap_err().to_string();
        assert!(e.contains("missing.pfm"), "{e}");
        assert!(write_pfm(&d.join("w.pfm"), &[1.0; 5], 3, 2).is_err());
    }

    #[test]
    fn truncated_and_corrupted_files_give_errors_not_panics() {
        let d = scratch("fuzz");
        let good = d.join("good.pfm");
        write_pfm(&good, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3, 2).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let p = d.join("bad.pfm");
        for cut in 0..bytes.len() {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            assert!(read_pfm(&p).is_err(), "cut at {cut}");
        }
        let mut rng = tensor::Rng::new(3);
        for _ in 0..500 {
            let mut b = bytes.clone();
            let i = rng.below(b.len());
            b[i] = rng.below(256) as u8;
            std::fs::write(&p, &b).unwrap();
            // Any outcome but a panic.
            if let Ok((img, c)) = read_pfm(&p) {
                assert_eq!(img.data.len(), img.width * img.height * c);
            }
        }
    }
}

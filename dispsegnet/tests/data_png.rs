//! KITTI's 16-bit disparity files as the PNG standard stores them (samples
//! big-endian), independently of the PNG library: a file assembled here byte
//! by byte reads as value / 256, and what the writer writes reads back the
//! same.

mod support;

use dispsegnet::data::png_io::{read_disparity, read_gray16, write_disparity, write_gray16};
use support::mutate::crc32;

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in bytes {
        a = (a + x as u32) % 65521;
        b = (b + a) % 65521;
    }
    (b << 16) | a
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend((data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend(kind);
    out.extend(data);
    let crc = crc32(&out[start..]);
    out.extend(crc.to_be_bytes());
}

/// A 16-bit greyscale PNG with uncompressed (stored) deflate blocks.
fn png_gray16(width: u32, height: u32, values: &[u16]) -> Vec<u8> {
    let mut raw = Vec::new();
    for row in values.chunks(width as usize) {
        raw.push(0); // filter: none
        for v in row {
            raw.extend(v.to_be_bytes());
        }
    }
    let mut z = vec![0x78, 0x01];
    let blocks: Vec<&[u8]> = raw.chunks(65535).collect();
    for (i, b) in blocks.iter().enumerate() {
        z.push(u8::from(i + 1 == blocks.len()));
        z.extend((b.len() as u16).to_le_bytes());
        z.extend((!(b.len() as u16)).to_le_bytes());
        z.extend(*b);
    }
    z.extend(adler32(&raw).to_be_bytes());
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    let mut ihdr = Vec::new();
    ihdr.extend(width.to_be_bytes());
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([16, 0, 0, 0, 0]); // depth 16, greyscale, deflate, no filter, no interlace
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &z);
    chunk(&mut out, b"IEND", &[]);
    out
}

fn temp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("dispsegnet_png_{}_{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn hand_assembled_kitti_disparity_reads_as_value_over_256() {
    let dir = temp("hand");
    let (w, h) = (5u32, 3u32);
    // 0 = no ground truth; 0x0102 = 258 → 1.0078125; 65535 → 255.996...
    let values: Vec<u16> = vec![
        0, 256, 0x0102, 12_345, 65_535, 1, 2, 3, 4, 5, 512, 768, 1024, 1280, 40_000,
    ];
    let path = dir.join("000000_10.png");
    std::fs::write(&path, png_gray16(w, h, &values)).unwrap();
    let raw = read_gray16(&path).unwrap();
    assert_eq!((raw.width, raw.height), (5, 3));
    assert_eq!(raw.data, values);
    let d = read_disparity(&path).unwrap();
    let expect: Vec<f32> = values.iter().map(|&v| v as f32 / 256.0).collect();
    assert_eq!(d.data, expect);
    assert_eq!(d.data[2], 258.0 / 256.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn written_disparity_reads_back() {
    let dir = temp("roundtrip");
    let (w, h) = (7usize, 4usize);
    let d: Vec<f32> = (0..w * h)
        .map(|k| {
            if k % 5 == 0 {
                0.0
            } else {
                k as f32 * 3.7 + 0.25
            }
        })
        .collect();
    let path = dir.join("d.png");
    write_disparity(&path, &d, w, h).unwrap();
    let back = read_disparity(&path).unwrap();
    for (a, b) in d.iter().zip(&back.data) {
        assert!((a - b).abs() <= 0.5 / 256.0, "{a} vs {b}");
    }
    assert_eq!(back.data[0], 0.0);
    // The raw values are d·256, rounded.
    let raw = read_gray16(&path).unwrap();
    assert_eq!(raw.data[1], (d[1] * 256.0).round() as u16);
    let v: Vec<u16> = vec![0x0102; w * h];
    write_gray16(&path, &v, w, h).unwrap();
    assert_eq!(read_gray16(&path).unwrap().data, v);
    let _ = std::fs::remove_dir_all(&dir);
}

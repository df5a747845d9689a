//! The PLY point cloud, read back with a small independent PLY reader.

use std::path::{Path, PathBuf};

use dispsegnet::output::{write_point_cloud, CloudSource, PlyFormat};
use dispsegnet::Error;

/// One vertex as read back: x, y, z, r, g, b, class.
#[derive(Debug, Clone, PartialEq)]
struct Vertex {
    xyz: [f32; 3],
    rgb: [u8; 3],
    class: u8,
}

/// Reads a PLY of one `vertex` element with float x, y, z and uchar red,
/// green, blue, class (ascii or binary little-endian), checking the header.
fn read_ply(path: &Path) -> Vec<Vertex> {
    let bytes = std::fs::read(path).unwrap();
    let end = b"end_header\n";
    let split = bytes
        .windows(end.len())
        .position(|w| w == end)
        .expect("no end_header")
        + end.len();
    let header = std::str::from_utf8(&bytes[..split]).unwrap();
    let mut lines = header.lines();
    assert_eq!(lines.next(), Some("ply"));
    let (mut format, mut count, mut props) = (String::new(), 0usize, Vec::new());
    for line in lines {
        let f: Vec<&str> = line.split_whitespace().collect();
        match f.as_slice() {
            ["format", fmt, "1.0"] => format = fmt.to_string(),
            ["element", "vertex", n] => count = n.parse().unwrap(),
            ["element", other, ..] => panic!("unexpected element {other}"),
            ["property", ty, name] => props.push((ty.to_string(), name.to_string())),
            ["comment", ..] | ["end_header"] => {}
            other => panic!("unexpected header line {other:?}"),
        }
    }
    let expect: Vec<(String, String)> = [
        ("float", "x"),
        ("float", "y"),
        ("float", "z"),
        ("uchar", "red"),
        ("uchar", "green"),
        ("uchar", "blue"),
        ("uchar", "class"),
    ]
    .iter()
    .map(|(t, n)| (t.to_string(), n.to_string()))
    .collect();
    assert_eq!(props, expect);
    let body = &bytes[split..];
    match format.as_str() {
        "ascii" => {
            let text = std::str::from_utf8(body).unwrap();
            let rows: Vec<&str> = text.lines().collect();
            assert_eq!(rows.len(), count);
            rows.iter()
                .map(|r| {
                    let f: Vec<&str> = r.split_whitespace().collect();
                    assert_eq!(f.len(), 7);
                    Vertex {
                        xyz: [0, 1, 2].map(|k| f[k].parse().unwrap()),
                        rgb: [3, 4, 5].map(|k| f[k].parse().unwrap()),
                        class: f[6].parse().unwrap(),
                    }
                })
                .collect()
        }
        "binary_little_endian" => {
            assert_eq!(body.len(), count * 16, "binary body size");
            body.chunks_exact(16)
                .map(|c| Vertex {
                    xyz: [0, 1, 2]
                        .map(|k| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap())),
                    rgb: [c[12], c[13], c[14]],
                    class: c[15],
                })
                .collect()
        }
        other => panic!("unknown format {other}"),
    }
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dispsegnet_ply_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn close(a: f32, b: f64) -> bool {
    (a as f64 - b).abs() <= 1e-6 * b.abs().max(1.0)
}

/// 4 × 3 pixels, focal 100 px, baseline 0.5 m (f·B = 50), principal point
/// (1.5, 1). Three pixels have disparity above 5.
fn hand_made() -> (Vec<f32>, Vec<u8>, Vec<u8>) {
    let nan = f32::NAN;
    #[rustfmt::skip]
    let disp = vec![
        10.0, 0.0, 5.0, -1.0,
        3.0,  5.5, nan, 4.99,
        0.0,  0.0, 0.0, 25.0,
    ];
    let rgb: Vec<u8> = (0..36).map(|k| k as u8 * 7).collect();
    let classes: Vec<u8> = (0..12).map(|k| k as u8).collect();
    (disp, rgb, classes)
}

#[test]
fn hand_made_cloud_reads_back_in_both_formats() {
    let dir = temp("hand");
    let (disp, rgb, classes) = hand_made();
    let src = CloudSource {
        width: 4,
        height: 3,
        disparity: &disp,
        rgb: &rgb,
        classes: Some(&classes),
        focal: 100.0,
        baseline: 0.5,
    };
    // Pixel (0, 0), d 10: Z 5, X (0 − 1.5)·5/100, Y (0 − 1)·5/100.
    // Pixel (1, 1), d 5.5: Z 50/5.5, X −0.5·Z/100, Y 0.
    // Pixel (3, 2), d 25: Z 2, X 1.5·2/100, Y 1·2/100.
    let z1 = 50.0 / 5.5;
    let expect = [
        ([-0.075, -0.05, 5.0], 0usize),
        ([-0.5 * z1 / 100.0, 0.0, z1], 5),
        ([0.03, 0.02, 2.0], 11),
    ];
    for format in [PlyFormat::Ascii, PlyFormat::BinaryLittleEndian] {
        let path = dir.join(format!("{format:?}/cloud.ply"));
        let n = write_point_cloud(&path, &src, format).unwrap();
        assert_eq!(n, 3);
        let v = read_ply(&path);
        assert_eq!(v.len(), 3, "{format:?}");
        for (p, (xyz, pix)) in v.iter().zip(expect) {
            for k in 0..3 {
                assert!(
                    close(p.xyz[k], xyz[k]),
                    "{format:?} pixel {pix}: {:?} vs {xyz:?}",
                    p.xyz
                );
            }
            assert_eq!(p.rgb, [rgb[3 * pix], rgb[3 * pix + 1], rgb[3 * pix + 2]]);
            assert_eq!(p.class, classes[pix]);
        }
    }
    // Without classes every point has class 255.
    let path = dir.join("noclass.ply");
    write_point_cloud(
        &path,
        &CloudSource {
            classes: None,
            ..src
        },
        PlyFormat::Ascii,
    )
    .unwrap();
    assert!(read_ply(&path).iter().all(|p| p.class == 255));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn points_project_back_to_their_pixels() {
    // A larger map: every point re-projects onto the pixel it came from, at
    // the disparity it came from.
    let dir = temp("reproject");
    let (w, h) = (37usize, 21usize);
    let disp: Vec<f32> = (0..w * h).map(|k| (k % 23) as f32 * 1.7).collect();
    let rgb = vec![128u8; 3 * w * h];
    let (focal, baseline) = (250.0, 0.54);
    let src = CloudSource {
        width: w,
        height: h,
        disparity: &disp,
        rgb: &rgb,
        classes: None,
        focal,
        baseline,
    };
    let path = dir.join("c.ply");
    let n = write_point_cloud(&path, &src, PlyFormat::BinaryLittleEndian).unwrap();
    let kept: Vec<usize> = (0..w * h).filter(|&k| disp[k] > 5.0).collect();
    assert_eq!(n, kept.len());
    let v = read_ply(&path);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    for (p, &k) in v.iter().zip(&kept) {
        let [x, y, z] = p.xyz.map(|c| c as f64);
        let (u, vv) = (focal * x / z + cx, focal * y / z + cy);
        assert!((u - (k % w) as f64).abs() < 1e-3 && (vv - (k / w) as f64).abs() < 1e-3);
        assert!((focal * baseline / z - disp[k] as f64).abs() < 1e-4);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_inputs_name_the_file_and_write_nothing() {
    let dir = temp("bad");
    let (disp, rgb, classes) = hand_made();
    let src = CloudSource {
        width: 4,
        height: 3,
        disparity: &disp,
        rgb: &rgb,
        classes: Some(&classes),
        focal: 100.0,
        baseline: 0.5,
    };
    let path = dir.join("x.ply");
    let cases = [
        (
            CloudSource {
                rgb: &rgb[..30],
                ..src
            },
            "colour image has 30 values, expected 36",
        ),
        (
            CloudSource {
                disparity: &disp[..11],
                ..src
            },
            "disparity has 11 values",
        ),
        (
            CloudSource {
                classes: Some(&classes[..3]),
                ..src
            },
            "class map",
        ),
        (
            CloudSource { focal: 0.0, ..src },
            "focal length 0 must be positive",
        ),
        (
            CloudSource {
                baseline: f64::NAN,
                ..src
            },
            "baseline",
        ),
    ];
    for (bad, msg) in cases {
        let e = write_point_cloud(&path, &bad, PlyFormat::Ascii).unwrap_err();
        let s = e.to_string();
        assert!(matches!(e, Error::NotWritten { .. }), "{s}");
        assert!(s.contains("x.ply") && s.contains(msg), "{s}");
        assert!(!path.exists());
    }
    // A parent that is a file: a write error naming the path.
    std::fs::write(dir.join("file"), b"").unwrap();
    let under = dir.join("file/c.ply");
    let e = write_point_cloud(&under, &src, PlyFormat::Ascii).unwrap_err();
    assert!(
        matches!(e, Error::Write(_)) && e.to_string().contains("file/c.ply"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

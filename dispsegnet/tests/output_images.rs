//! The PNG outputs, read back through the data module's strict PNG reader.

use std::path::PathBuf;

use dispsegnet::data::labels::PALETTE;
use dispsegnet::data::png_io::{read_disparity, read_gray16, read_rgb8};
use dispsegnet::output::{
    write_disparity_color_png, write_disparity_png, write_error_map_png, write_segmentation_png,
};
use dispsegnet::Error;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dispsegnet_out_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn px(rgb: &[u8], i: usize) -> [u8; 3] {
    [rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]
}

#[test]
fn disparity_png_is_kitti_16_bit() {
    let dir = temp("disp16");
    let d = [0.0, 1.0, 3.7, 100.25, -2.0, f32::NAN, 300.0, 0.001];
    let path = dir.join("sub/d.png");
    write_disparity_png(&path, &d, 4, 2).unwrap();
    let raw = read_gray16(&path).unwrap();
    assert_eq!((raw.width, raw.height), (4, 2));
    assert_eq!(raw.data, vec![0, 256, 947, 25664, 0, 0, 65535, 1]);
    // And the KITTI reader reads it as d (to 1/256 px).
    let back = read_disparity(&path).unwrap();
    assert!((back.data[2] - 3.7).abs() <= 0.5 / 256.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn colour_disparity_uses_the_kitti_false_colours() {
    let dir = temp("dispcolor");
    let path = dir.join("c.png");
    // Range 0..=64 given: 0 black, 64 and above white, 64 · 0.114 (end of the first bin) blue.
    let blue = 64.0 * 0.114;
    let d = [0.0, 64.0, 100.0, blue, f32::NAN, 32.0];
    write_disparity_color_png(&path, &d, 3, 2, Some(64.0)).unwrap();
    let img = read_rgb8(&path).unwrap();
    assert_eq!(px(&img.data, 0), [0, 0, 0]);
    assert_eq!(px(&img.data, 1), [255, 255, 255]);
    assert_eq!(px(&img.data, 2), [255, 255, 255]);
    assert_eq!(px(&img.data, 3), [0, 0, 255]);
    assert_eq!(px(&img.data, 4), [0, 0, 0]);
    // Without a maximum, the map's own maximum is white.
    write_disparity_color_png(&path, &[2.0, 8.0, 0.0, 4.0], 2, 2, None).unwrap();
    let img = read_rgb8(&path).unwrap();
    assert_eq!(px(&img.data, 1), [255, 255, 255]);
    assert_ne!(px(&img.data, 0), px(&img.data, 3));
    let e = write_disparity_color_png(&path, &d, 3, 2, Some(0.0)).unwrap_err();
    assert!(e.to_string().contains("c.png") && e.to_string().contains("maximum disparity"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn segmentation_uses_the_cityscapes_palette() {
    let dir = temp("seg");
    let path = dir.join("s.png");
    let ids: Vec<u8> = (0..19).chain([255]).collect();
    write_segmentation_png(&path, &ids, 5, 4).unwrap();
    let img = read_rgb8(&path).unwrap();
    for (t, colour) in PALETTE.iter().enumerate() {
        assert_eq!(px(&img.data, t), *colour);
    }
    assert_eq!(PALETTE[0], [128, 64, 128]); // road
    assert_eq!(PALETTE[13], [0, 0, 142]); // car
    assert_eq!(px(&img.data, 19), [0, 0, 0]);
    // A value that is no train id is refused and nothing is written.
    let bad_path = dir.join("bad.png");
    let mut bad = ids.clone();
    bad[7] = 19;
    let e = write_segmentation_png(&bad_path, &bad, 5, 4).unwrap_err();
    let s = e.to_string();
    assert!(matches!(e, Error::NotWritten { .. }), "{s}");
    assert!(
        s.contains("bad.png") && s.contains("value 19 at (x 2, y 1)"),
        "{s}"
    );
    assert!(!bad_path.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn error_map_colours_by_the_d1_threshold() {
    let dir = temp("err");
    let path = dir.join("e.png");
    // gt 100 (5 % = 5 px) and gt 20 (3 px decides).
    let gt = [100.0, 100.0, 20.0, 20.0, 0.0, 20.0, 100.0, 50.0];
    let noc = [100.0, 100.0, 20.0, 20.0, 0.0, 0.0, 100.0, 50.0];
    let disp = [100.0, 94.0, 22.9, 23.0, 7.0, 20.0, 0.0, 50.2];
    write_error_map_png(&path, &disp, &gt, Some(&noc), 4, 2).unwrap();
    let img = read_rgb8(&path).unwrap();
    let c: Vec<[u8; 3]> = (0..8).map(|i| px(&img.data, i)).collect();
    assert_eq!(c[0], [49, 54, 149]); // exact
    assert_eq!(c[1], [254, 224, 144]); // 6 px of 100: n = 1.2
    assert_eq!(c[2], [224, 243, 248]); // 2.9 px of 20: n = 0.97
    assert_eq!(c[3], [254, 224, 144]); // 3 px of 20: n = 1
    assert_eq!(c[4], [0, 0, 0]); // no ground truth
    assert_eq!(c[5], [49 / 2, 54 / 2, 149 / 2]); // occluded: half brightness
    assert_eq!(c[6], [165, 0, 38]); // no prediction: error 100
    assert_eq!(c[7], [69, 117, 180]); // 0.2 of 50: n = 0.067
                                      // Without noc nothing is dimmed.
    write_error_map_png(&path, &disp, &gt, None, 4, 2).unwrap();
    assert_eq!(px(&read_rgb8(&path).unwrap().data, 5), [49, 54, 149]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wrong_sizes_name_the_file_and_the_buffer() {
    let dir = temp("sizes");
    let p = dir.join("x.png");
    let d = [1.0f32; 6];
    let checks: Vec<(Result<(), Error>, &str)> = vec![
        (
            write_disparity_png(&p, &d, 4, 2),
            "disparity has 6 values, expected 8 for 4x2",
        ),
        (
            write_disparity_color_png(&p, &d, 2, 2, None),
            "disparity has 6 values, expected 4",
        ),
        (
            write_segmentation_png(&p, &[0; 5], 3, 2),
            "segmentation has 5 values",
        ),
        (
            write_error_map_png(&p, &d, &d[..4], None, 3, 2),
            "ground truth (occ) has 4 values",
        ),
        (
            write_error_map_png(&p, &d, &d, Some(&d[..5]), 3, 2),
            "ground truth (noc) has 5",
        ),
        (write_disparity_png(&p, &[], 0, 3), "empty image"),
    ];
    for (r, msg) in checks {
        let s = r.unwrap_err().to_string();
        assert!(s.contains("x.png") && s.contains(msg), "{s}");
    }
    assert!(!p.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_png_is_replaced_whole_or_not_at_all() {
    let dir = temp("atomic");
    let p = dir.join("d.png");
    write_disparity_png(&p, &[1.0; 8], 4, 2).unwrap();
    write_disparity_png(&p, &[2.0; 4], 2, 2).unwrap();
    let back = read_gray16(&p).unwrap();
    assert_eq!((back.width, back.height), (2, 2));
    // A folder where the file should go: the write fails, naming the file,
    // and leaves the folder as it was and no temporary file beside it.
    let blocked = dir.join("blocked.png");
    std::fs::create_dir(&blocked).unwrap();
    let e = write_disparity_png(&blocked, &[1.0; 4], 2, 2).unwrap_err();
    assert!(matches!(e, Error::Write(_)), "{e}");
    assert!(e.to_string().contains("blocked.png"), "{e}");
    assert!(blocked.is_dir());
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["blocked.png", "d.png"]);
    let _ = std::fs::remove_dir_all(&dir);
}

//! A folder of one's own pairs (`--data pairs:DIR`): each layout, PNG and
//! JPEG, each ground-truth format, `--scale`, a named validation split,
//! and one clear error naming the file for each kind of bad folder.

use std::path::{Path, PathBuf};

use dispsegnet::data::pfm::write_pfm;
use dispsegnet::data::png_io::{write_gray16, write_gray8, write_rgb8};
use dispsegnet::data::{Dataset, PairsDataset, PairsSource, Split};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dispsegnet-pairs-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A `w × h` image whose pixels depend on `seed` and the position.
fn pixels(w: usize, h: usize, seed: u8) -> Vec<u8> {
    (0..w * h * 3)
        .map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed))
        .collect()
}

fn png(path: &Path, w: usize, h: usize, seed: u8) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_rgb8(path, &pixels(w, h, seed), w, h).unwrap();
}

fn jpeg(path: &Path, w: usize, h: usize, seed: u8) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let img = image::RgbImage::from_raw(w as u32, h as u32, pixels(w, h, seed)).unwrap();
    img.save_with_format(path, image::ImageFormat::Jpeg)
        .unwrap();
}

fn open(dir: &Path, split: Split) -> Result<PairsDataset, String> {
    PairsDataset::open(&PairsSource::new(dir), split).map_err(|e| e.to_string())
}

#[track_caller]
fn refused(dir: &Path, needles: &[&str]) {
    let e = open(dir, Split::All).expect_err("a bad folder opened");
    assert_eq!(e.lines().count(), 1, "{e}");
    for n in needles {
        assert!(e.contains(n), "'{e}' does not mention '{n}'");
    }
}

#[test]
fn left_right_folders_of_jpeg_and_png_with_kitti_ground_truth() {
    let d = scratch("lr");
    jpeg(&d.join("left/a.jpg"), 20, 10, 1);
    jpeg(&d.join("right/a.jpeg"), 20, 10, 2);
    png(&d.join("left/b.png"), 20, 10, 3);
    // A JPEG named .png is read by its content.
    jpeg(&d.join("right/b.png"), 20, 10, 4);
    write_gray16(&d.join("disp/a.png"), &[256 * 5; 200], 20, 10).unwrap();
    let mut gt = vec![3.5f32; 200];
    gt[0] = f32::INFINITY;
    write_pfm(&d.join("disp/b.pfm"), &gt, 20, 10).unwrap();
    let ds = open(&d, Split::All).unwrap();
    assert_eq!(ds.len(), 2);
    assert_eq!((ds.name(0), ds.name(1)), ("a".into(), "b".into()));
    assert!(ds.has_disparity() && !ds.has_labels());
    let a = ds.get(0).unwrap();
    assert_eq!((a.width, a.height, a.left.len()), (20, 10, 600));
    assert!(a.disp_occ.as_ref().unwrap().iter().all(|&v| v == 5.0));
    let b = ds.get(1).unwrap();
    let bd = b.disp_occ.unwrap();
    assert_eq!((bd[0], bd[1]), (0.0, 3.5), "+inf is no ground truth");
    // The PNG left image is read exactly.
    let expect: Vec<f32> = pixels(20, 10, 3)
        .chunks(3)
        .map(|p| p[0] as f32 / 127.5 - 1.0)
        .collect();
    assert_eq!(&b.left[..200], &expect[..]);
    assert!(ds.source().contains("left/ and right/"), "{}", ds.source());
}

#[test]
fn suffix_names_and_middlebury_scenes() {
    let d = scratch("suffix");
    for (n, s) in [("x", 1), ("y", 2), ("z", 3)] {
        jpeg(&d.join(format!("{n}_left.jpg")), 16, 8, s);
        jpeg(&d.join(format!("{n}_right.jpg")), 16, 8, s + 10);
    }
    let ds = open(&d, Split::All).unwrap();
    assert_eq!(ds.len(), 3);
    assert_eq!(ds.name(2), "z");
    assert!(!ds.has_disparity());
    assert!(ds.get(1).unwrap().disp_occ.is_none());

    let m = scratch("middlebury");
    for scene in ["Aloe", "Baby1"] {
        png(&m.join(scene).join("im0.png"), 12, 6, 1);
        png(&m.join(scene).join("im1.png"), 12, 6, 2);
    }
    write_pfm(&m.join("Aloe/disp0GT.pfm"), &[7.0; 72], 12, 6).unwrap();
    std::fs::create_dir_all(m.join("notes")).unwrap();
    let ds = open(&m, Split::All).unwrap();
    assert_eq!(
        (ds.len(), ds.name(0), ds.name(1)),
        (2, "Aloe".into(), "Baby1".into())
    );
    assert_eq!(ds.get(0).unwrap().disp_occ.unwrap()[5], 7.0);
    assert!(ds.get(1).unwrap().disp_occ.is_none());
    // One scene: the folder itself.
    let one = open(&m.join("Aloe"), Split::All).unwrap();
    assert_eq!((one.len(), one.name(0)), (1, "Aloe".into()));
}

#[test]
fn scale_resizes_images_and_ground_truth() {
    let d = scratch("scale");
    png(&d.join("p_left.png"), 40, 20, 1);
    png(&d.join("p_right.png"), 40, 20, 2);
    write_gray16(&d.join("disp/p.png"), &[256 * 12; 800], 40, 20).unwrap();
    let src = PairsSource {
        scale: 0.5,
        ..PairsSource::new(&d)
    };
    let s = PairsDataset::open(&src, Split::All)
        .unwrap()
        .get(0)
        .unwrap();
    assert_eq!((s.width, s.height, s.left.len()), (20, 10, 600));
    assert!(s.disp_occ.unwrap().iter().all(|&v| v == 6.0));
    for bad in [0.0, -1.0, f64::NAN] {
        let e = PairsDataset::open(
            &PairsSource {
                scale: bad,
                ..PairsSource::new(&d)
            },
            Split::All,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("--scale"), "{e}");
    }
}

#[test]
fn eight_bit_ground_truth_needs_its_scale() {
    let d = scratch("gt8");
    png(&d.join("left/p.png"), 8, 4, 1);
    png(&d.join("right/p.png"), 8, 4, 2);
    write_gray8(&d.join("disp/p.png"), &[40; 32], 8, 4).unwrap();
    // Refused when the folder is opened (the PNG header gives the bit
    // depth), before a run writes anything.
    let e = open(&d, Split::All).expect_err("refused at opening");
    assert!(
        e.contains("disp/p.png") && e.contains("--disp-scale"),
        "{e}"
    );
    let src = PairsSource {
        disp_scale: Some(4.0),
        ..PairsSource::new(&d)
    };
    let s = PairsDataset::open(&src, Split::All)
        .unwrap()
        .get(0)
        .unwrap();
    assert!(s.disp_occ.unwrap().iter().all(|&v| v == 10.0));
}

#[test]
fn the_validation_split_is_the_last_fifth_or_the_pairs_named() {
    let d = scratch("split");
    for i in 0..5 {
        png(&d.join(format!("left/{i}.png")), 8, 4, i);
        png(&d.join(format!("right/{i}.png")), 8, 4, i);
    }
    let names = |ds: &PairsDataset| (0..ds.len()).map(|i| ds.name(i)).collect::<Vec<_>>();
    assert_eq!(names(&open(&d, Split::Val).unwrap()), ["4"]);
    assert_eq!(open(&d, Split::Train).unwrap().len(), 4);
    let src = |val: &[&str]| PairsSource {
        val: val.iter().map(|s| s.to_string()).collect(),
        ..PairsSource::new(&d)
    };
    let val = PairsDataset::open(&src(&["0", "2"]), Split::Val).unwrap();
    assert_eq!(names(&val), ["0", "2"]);
    let train = PairsDataset::open(&src(&["0", "2"]), Split::Train).unwrap();
    assert_eq!(names(&train), ["1", "3", "4"]);
    assert_eq!(
        PairsDataset::open(&src(&["0"]), Split::All).unwrap().len(),
        5
    );
    let e = PairsDataset::open(&src(&["9"]), Split::Val)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--val 9") && e.contains("0, 1, 2, 3, 4"), "{e}");
}

#[test]
fn bad_folders_get_one_error_naming_the_file() {
    // A left image without its right one.
    let d = scratch("unmatched-left");
    png(&d.join("left/a.png"), 8, 4, 1);
    png(&d.join("left/b.png"), 8, 4, 1);
    png(&d.join("right/a.png"), 8, 4, 1);
    refused(&d, &["left/b.png", "no matching right image", "right/b."]);
    // A right image without its left one, in each layout.
    let d = scratch("unmatched-right");
    png(&d.join("a_left.png"), 8, 4, 1);
    png(&d.join("a_right.png"), 8, 4, 1);
    png(&d.join("c_right.jpg"), 8, 4, 1);
    refused(&d, &["c_right.jpg", "no matching left image"]);
    let d = scratch("unmatched-scene");
    png(&d.join("s/im1.png"), 8, 4, 1);
    refused(&d, &["s/im1.png", "no matching left image"]);
    // Two sizes in a pair.
    let d = scratch("sizes");
    jpeg(&d.join("a_left.jpg"), 8, 4, 1);
    jpeg(&d.join("a_right.jpg"), 10, 4, 1);
    refused(&d, &["a_right.jpg", "10x4", "a_left.jpg", "8x4"]);
    // Ground truth of another size, PNG and PFM.
    let d = scratch("gt-size");
    png(&d.join("left/a.png"), 8, 4, 1);
    png(&d.join("right/a.png"), 8, 4, 1);
    write_gray16(&d.join("disp/a.png"), &[1; 16], 4, 4).unwrap();
    refused(&d, &["disp/a.png", "4x4", "8x4"]);
    let d = scratch("gt-size-pfm");
    png(&d.join("s/im0.png"), 8, 4, 1);
    png(&d.join("s/im1.png"), 8, 4, 1);
    write_pfm(&d.join("s/disp0.pfm"), &[1.0; 8], 8, 1).unwrap();
    refused(&d, &["s/disp0.pfm", "8x1"]);
    // A missing ground-truth file where disp/ exists.
    let d = scratch("gt-missing");
    png(&d.join("left/a.png"), 8, 4, 1);
    png(&d.join("right/a.png"), 8, 4, 1);
    std::fs::create_dir_all(d.join("disp")).unwrap();
    refused(&d, &["disp/a.pfm", "ground truth for", "left/a.png"]);
    // An empty folder, a folder of other files, and no folder at all.
    let d = scratch("empty");
    refused(&d, &["empty", "no stereo pairs found"]);
    std::fs::write(d.join("readme.txt"), "x").unwrap();
    refused(&d, &["no stereo pairs found"]);
    refused(&d.join("nowhere"), &["nowhere", "missing folder"]);
    // A file that is not an image.
    let d = scratch("not-image");
    std::fs::write(d.join("a_left.jpg"), "not a jpeg").unwrap();
    png(&d.join("a_right.jpg"), 8, 4, 1);
    refused(&d, &["a_left.jpg", "not a PNG or JPEG"]);
}

#[test]
fn crop_scales_multiply_the_training_pairs_only() {
    let d = scratch("crop-scales");
    for i in 0..5 {
        png(&d.join(format!("left/{i}.png")), 40, 20, i);
        png(&d.join(format!("right/{i}.png")), 40, 20, i);
    }
    let src = PairsSource {
        crop_scales: vec![1.0, 0.5],
        ..PairsSource::new(&d)
    };
    let train = PairsDataset::open(&src, Split::Train).unwrap();
    assert_eq!(train.len(), 8);
    let sizes: Vec<(usize, usize)> = [0, 4]
        .iter()
        .map(|&i| train.get(i).map(|s| (s.width, s.height)).unwrap())
        .collect();
    assert_eq!(sizes, [(40, 20), (20, 10)]);
    assert!(
        train.source().contains("crop scales 1, 0.5"),
        "{}",
        train.source()
    );
    assert_eq!(PairsDataset::open(&src, Split::Val).unwrap().len(), 1);
    let bad = PairsSource {
        crop_scales: vec![0.0],
        ..PairsSource::new(&d)
    };
    let e = PairsDataset::open(&bad, Split::Train)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--crop-scales 0"), "{e}");
}

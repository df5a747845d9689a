//! `scripts/aloe.py score` and `regions` on a hand-made scene whose figures
//! are known: a ground truth of two planes (10 px left of x = 20, 20 px
//! from there on, one pixel unknown) and a prediction that fattens the
//! near plane by three columns. Skipped, and says so, where Python has no
//! numpy or OpenCV (the script exits with status 3 there).

mod support;

use std::path::Path;
use std::process::Command;

use dispsegnet::data::pfm::write_pfm;
use support::temp_dir;

const W: usize = 40;
const H: usize = 20;

fn aloe_py(args: &[&Path]) -> Option<String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/aloe.py");
    let out = match Command::new("python3").arg(&script).args(args).output() {
        Ok(out) => out,
        Err(e) => {
            eprintln!("skipped: no python3 ({e})");
            return None;
        }
    };
    if out.status.code() == Some(3) {
        eprintln!("skipped: {}", String::from_utf8_lossy(&out.stderr).trim());
        return None;
    }
    assert!(
        out.status.success(),
        "aloe.py {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(String::from_utf8(out.stdout).unwrap())
}

#[test]
fn score_and_regions_place_a_fattened_edge() {
    let dir = temp_dir("aloe-script");
    let plane = |x: usize| if x < 20 { 10.0 } else { 20.0 };
    let mut gt: Vec<f32> = (0..H * W).map(|i| plane(i % W)).collect();
    gt[0] = f32::INFINITY;
    // The near plane (20 px) is right; the far one (10 px) reaches three
    // columns too far: x = 20, 21, 22 read 10 instead of 20.
    let pred: Vec<f32> = (0..H * W)
        .map(|i| {
            if (20..23).contains(&(i % W)) {
                10.0
            } else {
                plane(i % W)
            }
        })
        .collect();
    write_pfm(&dir.join("disp0GT.pfm"), &gt, W, H).unwrap();
    let pred_path = dir.join("pred.pfm");
    write_pfm(&pred_path, &pred, W, H).unwrap();

    let Some(score) = aloe_py(&[Path::new("score"), &dir, &pred_path]) else {
        return;
    };
    // 60 wrong pixels (3 columns × 20 rows) of 799 known.
    assert!(score.contains("bad-2.0 7.51%"), "{score}");
    assert!(score.contains("over 799 pixels"), "{score}");

    let regions = aloe_py(&[Path::new("regions"), &dir, &pred_path]).unwrap();
    let line = |name: &str| {
        regions
            .lines()
            .find(|l| l.contains(name))
            .unwrap_or_else(|| panic!("no '{name}' line in\n{regions}"))
            .to_string()
    };
    // The jump lies between x = 19 and 20; within 3 px of it: x = 16..=23,
    // 160 pixels, the 60 wrong ones among them.
    let near = line("within 3 px of a discontinuity");
    for part in [
        "20.0% of the pixels",
        "37.5% bad there",
        "100.0% of all bad",
    ] {
        assert!(near.contains(part), "{near}");
    }
    let far = line("farther than 10 px from one");
    assert!(far.contains("0.0% of all bad"), "{far}");
    // x < disparity: the 10 first columns of the far plane, less the
    // unknown pixel: 199 of 799.
    let border = line("left border");
    assert!(
        border.contains("24.9% of the pixels") && border.contains("0.0% bad there"),
        "{border}"
    );
    assert!(line("disparity above 64 px").contains("0.0% of the pixels"));
}

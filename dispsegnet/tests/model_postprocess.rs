//! Post-processing (SPEC §5) on hand-made cases whose answers are worked
//! out below.

use dispsegnet::postprocess::{fill_invalid, left_right_mask, median_filter_mask, postprocess};
use tensor::Tensor;

fn t(v: &[f64], shape: &[usize]) -> Tensor {
    Tensor::from_vec(v.to_vec(), shape)
}

/// `h×w` ones with zeros where `zero(y, x)`.
fn mask(h: usize, w: usize, zero: impl Fn(usize, usize) -> bool) -> Tensor {
    let v: Vec<f64> = (0..h * w)
        .map(|i| if zero(i / w, i % w) { 0.0 } else { 1.0 })
        .collect();
    t(&v, &[1, 1, h, w])
}

fn at(m: &Tensor, w: usize, y: usize, x: usize) -> f64 {
    m.to_vec_f64()[y * w + x]
}

#[test]
fn median_keeps_the_majority_of_each_window() {
    // 9×9 ones with a 5×5 block of zeros at rows/cols 2..=6.
    let m = mask(9, 9, |y, x| (2..=6).contains(&y) && (2..=6).contains(&x));
    let f = median_filter_mask(&m, 5);
    // Centre (4,4): its window is the block, 25 zeros → 0.
    assert_eq!(at(&f, 9, 4, 4), 0.0);
    // Block corner (2,2): window rows/cols 0..=4 holds 3×3 = 9 zeros → 1.
    assert_eq!(at(&f, 9, 2, 2), 1.0);
    // (2,3): rows 0..=4 × cols 1..=5 holds 3×4 = 12 zeros, 13 ones → 1.
    assert_eq!(at(&f, 9, 2, 3), 1.0);
    // (2,4): rows 0..=4 × cols 2..=6 holds 3×5 = 15 zeros → 0.
    assert_eq!(at(&f, 9, 2, 4), 0.0);
    // (3,3): rows/cols 1..=5 hold 4×4 = 16 zeros → 0.
    assert_eq!(at(&f, 9, 3, 3), 0.0);
}

#[test]
fn median_removes_specks_and_replicates_the_border() {
    // An isolated zero disappears.
    let m = mask(7, 7, |y, x| y == 3 && x == 3);
    assert!(median_filter_mask(&m, 5)
        .to_vec_f64()
        .iter()
        .all(|&v| v == 1.0));
    // A zero first column: at x = 0 the window's columns are 0,0,0,1,2
    // (replicated), 15 zeros → 0; at x = 1 they are 0,0,1,2,3, 10 zeros → 1.
    let m = mask(5, 5, |_, x| x == 0);
    let f = median_filter_mask(&m, 5);
    for y in 0..5 {
        assert_eq!(at(&f, 5, y, 0), 0.0);
        assert_eq!(at(&f, 5, y, 1), 1.0);
    }
}

#[test]
fn fill_takes_the_left_neighbour_else_the_right() {
    let d = t(
        &[
            5.0, 8.0, 9.0, 7.0, 1.0, // failed 1, 2, 4: 5, 5, then 7
            6.0, 6.5, 3.0, 4.0, 2.0, // failed 0, 1: nothing on the left, 3 on the right
            1.0, 2.0, 3.0, 4.0, 5.0, // no valid pixel: left as it is
        ],
        &[1, 1, 3, 5],
    );
    let v = t(
        &[
            1.0, 0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 1.0, 1.0, 1.0, //
            0.0, 0.0, 0.0, 0.0, 0.0,
        ],
        &[1, 1, 3, 5],
    );
    let f = fill_invalid(&d, &v).to_vec_f64();
    assert_eq!(
        f,
        vec![
            5.0, 5.0, 5.0, 7.0, 7.0, //
            3.0, 3.0, 3.0, 4.0, 2.0, //
            1.0, 2.0, 3.0, 4.0, 5.0
        ]
    );
}

#[test]
fn left_right_check_by_hand() {
    // D_L = 2 everywhere; D_R = 2 except 5 at x = 2. The right disparity
    // seen from the left at x samples D_R at clamp(x − 2, 0, 7): only x = 4
    // lands on x = 2 and differs by 3 > 1.
    let dl = t(&[2.0; 8], &[1, 1, 1, 8]);
    let dr = t(&[2.0, 2.0, 5.0, 2.0, 2.0, 2.0, 2.0, 2.0], &[1, 1, 1, 8]);
    let m = left_right_mask(&dl, &dr, 1.0).to_vec_f64();
    assert_eq!(m, vec![1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0]);
    // The same as N×H×W maps.
    let m3 = left_right_mask(&dl.reshape(&[1, 1, 8]), &dr.reshape(&[1, 1, 8]), 1.0);
    assert_eq!(m3.shape(), &[1, 1, 8]);
    assert_eq!(m3.to_vec_f64(), m);
    // Halfway between samples: D_L(4) = 1.5 samples D_R at 2.5, the mean of
    // 5 and 2 = 3.5, off by 2; D_L(5) = 2.5 samples at 2.5 too, off by 1: kept.
    let dl = t(&[2.0, 2.0, 2.0, 2.0, 1.5, 2.5, 2.0, 2.0], &[1, 1, 1, 8]);
    let m = left_right_mask(&dl, &dr, 1.0).to_vec_f64();
    assert_eq!(m, vec![1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0]);
}

#[test]
fn postprocess_fills_a_failed_region() {
    // Five identical rows. D_L = 7 on x = 0..=5 and 2 on x = 6, 7; D_R = 10
    // on x = 0..=3, else 2. From the left, x ≤ 5 sees D_R at clamp(x − 7) = 0,
    // i.e. 10: off by 3, failed; x = 6, 7 see D_R(4), D_R(5) = 2: kept. The
    // median keeps that mask (at x = 5 the window holds 15 zeros; at x = 6,
    // 10). The failed pixels have no valid pixel on their left and take the
    // first on the right, 2.
    let row_l = [7.0, 7.0, 7.0, 7.0, 7.0, 7.0, 2.0, 2.0];
    let row_r = [10.0, 10.0, 10.0, 10.0, 2.0, 2.0, 2.0, 2.0];
    let dl = t(&row_l.repeat(5), &[1, 1, 5, 8]);
    let dr = t(&row_r.repeat(5), &[1, 1, 5, 8]);
    let out = postprocess(&dl, &dr);
    assert_eq!(out.shape(), &[1, 1, 5, 8]);
    assert!(out.to_vec_f64().iter().all(|&v| v == 2.0));
    // An isolated failure is undone by the median: D_R = 2 but 9 at (2, 2);
    // D_L = 2 but 2.4 at (2, 4), which samples D_R at 1.6, 0.4·2 + 0.6·9 =
    // 6.2, off by 3.8. Without the median it would take its left
    // neighbour's 2; with it, it keeps its 2.4.
    let mut l = vec![2.0; 40];
    l[2 * 8 + 4] = 2.4;
    let mut r = vec![2.0; 40];
    r[2 * 8 + 2] = 9.0;
    let (dl, dr) = (t(&l, &[1, 1, 5, 8]), t(&r, &[1, 1, 5, 8]));
    assert_eq!(left_right_mask(&dl, &dr, 1.0).to_vec_f64()[2 * 8 + 4], 0.0);
    assert_eq!(postprocess(&dl, &dr).to_vec_f64(), l);
}

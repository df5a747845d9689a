//! Float64 gradchecks of the kernel ops other than convolutions:
//! batch-norm, pooling, resizing, the warp and the cost volume, over
//! sizes, strides, paddings and edges.

use autograd::{gradcheck, GradcheckOptions, Var};
use tensor::{DType, Rng, Tensor, View};

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.0, 1.0, DType::F64, &mut Rng::new(seed))
}

fn uniform(shape: &[usize], low: f64, high: f64, seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, low, high, DType::F64, &mut Rng::new(seed))
}

/// A per-axis pair: kernel, stride, padding or output size.
type Win = [usize; 2];

fn assert_grads(what: &str, f: impl Fn(&[Var]) -> Var, inputs: &[Tensor]) {
    if let Err(e) = gradcheck(f, inputs, &GradcheckOptions::default()) {
        panic!("{what}: {e}");
    }
}

#[test]
fn batch_norm_train_and_eval_4d_and_5d() {
    for (shape, seed) in [
        (vec![2, 3, 3, 4], 1),
        (vec![3, 2, 2, 3, 3], 2),
        (vec![1, 2, 5, 1], 3),
    ] {
        let c = shape[1];
        let x = randn(&shape, seed).affine(1.5, 0.7);
        let w = uniform(&[c], 0.5, 1.5, seed + 10);
        let b = randn(&[c], seed + 20);
        let rm = randn(&[c], seed + 30);
        let rv = uniform(&[c], 0.5, 2.0, seed + 40);
        for training in [true, false] {
            assert_grads(
                &format!("batch_norm {shape:?} training={training}"),
                |v| {
                    v[0].batch_norm(&v[1], &v[2], &rm, &rv, training, 0.1, 1e-5)
                        .0
                },
                &[x.clone(), w.clone(), b.clone()],
            );
        }
    }
}

#[test]
fn batch_norm_training_and_its_batch_statistics() {
    // The entry point the layer uses in training (it blends the returned
    // statistics into its running ones itself).
    for shape in [&[2, 3, 4, 5][..], &[2, 2, 3, 2, 2]] {
        let c = shape[1];
        let (x, w, b) = (randn(shape, 1), uniform(&[c], 0.5, 1.5, 2), randn(&[c], 3));
        assert_grads(
            &format!("batch_norm_training {shape:?}"),
            |v| v[0].batch_norm_training(&v[1], &v[2], 1e-5).0,
            &[x.clone(), w.clone(), b.clone()],
        );
        let (_, stats) = Var::constant(x.clone()).batch_norm_training(
            &Var::constant(w),
            &Var::constant(b),
            1e-5,
        );
        // The mean over everything but the channel dim.
        let dims: Vec<isize> = (0..shape.len() as isize).filter(|&d| d != 1).collect();
        let mean = x.mean(&dims, false);
        let close = stats
            .mean
            .to_vec_f64()
            .iter()
            .zip(mean.to_vec_f64())
            .all(|(a, b)| (a - b).abs() < 1e-12);
        assert!(
            close,
            "batch mean {:?} against {:?}",
            stats.mean.to_vec_f64(),
            mean.to_vec_f64()
        );
    }
}

#[test]
fn batch_norm_running_statistics() {
    let x = randn(&[2, 2, 3, 2], 5);
    let (rm, rv) = (randn(&[2], 6), uniform(&[2], 0.5, 2.0, 7));
    let ones = Var::constant(Tensor::ones(&[2], DType::F64));
    let zeros = Var::constant(Tensor::zeros(&[2], DType::F64));
    let (y, running) =
        Var::constant(x.clone()).batch_norm(&ones, &zeros, &rm, &rv, true, 0.25, 0.0);
    let (mean, var) = running.expect("training returns running statistics");
    let xs = x.to_vec_f64();
    for ch in 0..2 {
        let vals: Vec<f64> = (0..2)
            .flat_map(|n| xs[(n * 2 + ch) * 6..(n * 2 + ch + 1) * 6].to_vec())
            .collect();
        let m = vals.iter().sum::<f64>() / 12.0;
        let v_unbiased = vals.iter().map(|a| (a - m).powi(2)).sum::<f64>() / 11.0;
        let want_mean = 0.75 * rm.to_vec_f64()[ch] + 0.25 * m;
        let want_var = 0.75 * rv.to_vec_f64()[ch] + 0.25 * v_unbiased;
        assert!((mean.to_vec_f64()[ch] - want_mean).abs() < 1e-12);
        assert!((var.to_vec_f64()[ch] - want_var).abs() < 1e-12);
        // The output is normalised by the biased variance.
        let ys: Vec<f64> = y.value().to_vec_f64();
        let out: Vec<f64> = (0..2)
            .flat_map(|n| ys[(n * 2 + ch) * 6..(n * 2 + ch + 1) * 6].to_vec())
            .collect();
        let var_out = out.iter().map(|a| a * a).sum::<f64>() / 12.0;
        assert!(
            (var_out - 1.0).abs() < 1e-10,
            "normalised variance {var_out}"
        );
    }
    let (_, none) = Var::constant(x).batch_norm(&ones, &zeros, &rm, &rv, false, 0.25, 1e-5);
    assert!(none.is_none());
}

#[test]
fn max_pool2d_strides_paddings_and_whole_input_kernel() {
    // (input shape, kernel, stride, padding)
    let cases: [(&[usize], Win, Win, Win); 5] = [
        (&[2, 2, 7, 6], [3, 3], [2, 2], [1, 1]),
        (&[1, 2, 5, 4], [5, 4], [1, 1], [0, 0]),
        (&[1, 1, 6, 7], [2, 3], [2, 1], [1, 1]),
        (&[1, 3, 4, 4], [2, 2], [2, 2], [0, 0]),
        (&[1, 1, 5, 5], [3, 1], [1, 3], [1, 0]),
    ];
    for (i, (shape, k, s, p)) in cases.into_iter().enumerate() {
        assert_grads(
            &format!("max_pool2d {shape:?} k{k:?} s{s:?} p{p:?}"),
            |v| v[0].max_pool2d(k, s, p),
            &[randn(shape, 100 + i as u64)],
        );
    }
}

#[test]
fn max_pool2d_ties_go_to_the_first_maximum() {
    let x = Var::param(Tensor::from_vec(vec![1.0f64, 3.0, 3.0, 2.0], &[1, 1, 2, 2]));
    x.max_pool2d([2, 2], [2, 2], [0, 0])
        .sum_all()
        .backward()
        .unwrap();
    assert_eq!(x.grad().unwrap().to_vec_f64(), vec![0.0, 1.0, 0.0, 0.0]);
}

/// PyTorch's scan: each window row-major, the first maximum wins, a NaN
/// wins (the last one), the index starts at the window's first in-bounds
/// element.
fn max_pool_reference(
    x: &[f64],
    h: usize,
    w: usize,
    k: Win,
    s: Win,
    p: Win,
) -> (Vec<f64>, Vec<usize>) {
    let out = |n: usize, a: usize| (n + 2 * p[a] - k[a]) / s[a] + 1;
    let (ho, wo) = (out(h, 0), out(w, 1));
    let (mut y, mut at) = (vec![], vec![]);
    for oh in 0..ho {
        for ow in 0..wo {
            let hs = (oh * s[0]) as isize - p[0] as isize;
            let ws = (ow * s[1]) as isize - p[1] as isize;
            let (h0, w0) = (hs.max(0) as usize, ws.max(0) as usize);
            let h1 = ((hs + k[0] as isize) as usize).min(h);
            let w1 = ((ws + k[1] as isize) as usize).min(w);
            let (mut best, mut idx) = (f64::NEG_INFINITY, h0 * w + w0);
            for ih in h0..h1 {
                for iw in w0..w1 {
                    if x[ih * w + iw] > best || x[ih * w + iw].is_nan() {
                        best = x[ih * w + iw];
                        idx = ih * w + iw;
                    }
                }
            }
            y.push(best);
            at.push(idx);
        }
    }
    (y, at)
}

#[test]
fn max_pool2d_matches_a_direct_scan_with_ties() {
    // Small integers make many ties; a −∞ row makes windows with no finite
    // value; in every other case two NaNs sit side by side.
    let cases: [(usize, usize, Win, Win, Win); 5] = [
        (7, 9, [3, 3], [2, 2], [1, 1]),
        (6, 5, [2, 2], [1, 1], [1, 0]),
        (5, 8, [3, 2], [1, 3], [0, 1]),
        (4, 4, [4, 4], [1, 1], [2, 2]),
        (9, 6, [3, 3], [3, 2], [1, 1]),
    ];
    for (i, (h, w, k, s, p)) in cases.into_iter().enumerate() {
        let mut x: Vec<f64> = uniform(&[h * w], 0.0, 3.0, 800 + i as u64)
            .to_vec_f64()
            .iter()
            .map(|v| v.floor())
            .collect();
        x[..w].fill(f64::NEG_INFINITY);
        let (want_y, want_at) = max_pool_reference(&x, h, w, k, s, p);
        let xv = Var::param(Tensor::from_vec(x, &[1, 1, h, w]));
        let y = xv.max_pool2d(k, s, p);
        assert_eq!(
            y.value().to_vec_f64(),
            want_y,
            "max_pool2d {h}x{w} k{k:?} s{s:?} p{p:?}"
        );
        y.sum_all().backward().unwrap();
        let mut want_g = vec![0.0; h * w];
        want_at.iter().for_each(|&a| want_g[a] += 1.0);
        assert_eq!(
            xv.grad().unwrap().to_vec_f64(),
            want_g,
            "max_pool2d gradient {h}x{w} k{k:?}"
        );
    }
}

#[test]
fn avg_pool2d_paddings_and_ceil_mode_overhang() {
    // (input shape, [kernel, stride, padding], ceil mode, output size)
    let cases: [(&[usize], [Win; 3], bool, Win); 7] = [
        (&[1, 2, 7, 9], [[3, 3], [1, 1], [0, 0]], false, [5, 7]),
        (&[2, 1, 7, 6], [[3, 3], [2, 2], [1, 1]], false, [4, 3]),
        // Ceil mode: the last window overhangs and averages what it holds.
        (&[1, 2, 7, 5], [[2, 2], [2, 2], [0, 0]], true, [4, 3]),
        (&[1, 1, 7, 8], [[3, 3], [2, 3], [1, 1]], true, [4, 3]),
        // Ceil mode drops a last window that would start in the padding.
        (&[1, 1, 5, 5], [[2, 2], [2, 2], [1, 1]], true, [3, 3]),
        // A kernel as big as the input, and one bigger than it in ceil mode.
        (&[1, 2, 4, 5], [[4, 5], [1, 1], [0, 0]], false, [1, 1]),
        (&[1, 1, 3, 5], [[4, 4], [4, 4], [0, 0]], true, [1, 2]),
    ];
    for (i, (shape, [k, s, p], ceil, out)) in cases.into_iter().enumerate() {
        let x = randn(shape, 200 + i as u64);
        let y = x.avg_pool2d(k, s, p, ceil);
        assert_eq!(&y.shape()[2..], &out, "avg_pool2d {shape:?} output size");
        assert_grads(
            &format!("avg_pool2d {shape:?} k{k:?} s{s:?} p{p:?} ceil={ceil}"),
            |v| v[0].avg_pool2d(k, s, p, ceil),
            &[x],
        );
    }
    // Without ceil mode a kernel larger than the padded input is an error.
    let x = randn(&[1, 1, 3, 5], 210);
    let r = std::panic::catch_unwind(|| x.avg_pool2d([4, 4], [4, 4], [0, 0], false));
    assert!(r.is_err(), "avg_pool2d: kernel larger than the input");
}

#[test]
fn avg_pool2d_partial_window_divides_by_its_count() {
    // 1×1×3×3 of ones, kernel 2 stride 2 ceil mode: every window averages to 1.
    let y = Tensor::ones(&[1, 1, 3, 3], DType::F64).avg_pool2d([2, 2], [2, 2], [0, 0], true);
    assert_eq!(y.to_vec_f64(), vec![1.0; 4]);
    // With padding, padded zeros count (count_include_pad): corner 1/4.
    let y = Tensor::ones(&[1, 1, 2, 2], DType::F64).avg_pool2d([2, 2], [2, 2], [1, 1], false);
    assert_eq!(y.to_vec_f64(), vec![0.25; 4]);
}

#[test]
fn resize_bilinear_up_down_both_alignments() {
    let cases: [(&[usize], [usize; 2]); 5] = [
        (&[1, 2, 3, 4], [7, 9]),
        (&[2, 1, 7, 9], [3, 4]),
        (&[1, 1, 4, 5], [4, 11]),
        (&[1, 1, 3, 4], [1, 1]),
        (&[1, 2, 1, 3], [5, 2]),
    ];
    for (i, (shape, size)) in cases.into_iter().enumerate() {
        for align in [false, true] {
            assert_grads(
                &format!("resize_bilinear {shape:?} -> {size:?} align={align}"),
                |v| v[0].resize_bilinear(size, align),
                &[randn(shape, 300 + i as u64)],
            );
        }
    }
}

#[test]
fn resize_bilinear_known_values() {
    let x = Tensor::from_vec(vec![0.0f64, 1.0], &[1, 1, 1, 2]);
    // Half-pixel centres: sources −0.25 (clamped to 0), 0.25, 0.75, 1.25.
    let y = x.resize_linear(&[1, 4], false).to_vec_f64();
    assert_eq!(y, vec![0.0, 0.25, 0.75, 1.0]);
    let y = x.resize_linear(&[1, 3], true).to_vec_f64();
    assert_eq!(y, vec![0.0, 0.5, 1.0]);
    // Output size 1 with aligned corners samples the first pixel.
    assert_eq!(x.resize_linear(&[1, 1], true).to_vec_f64(), vec![0.0]);
}

#[test]
fn resize_trilinear_up_down_both_alignments() {
    let cases: [(&[usize], [usize; 3]); 3] = [
        (&[1, 1, 2, 3, 4], [4, 5, 3]),
        (&[1, 2, 3, 2, 2], [2, 4, 1]),
        (&[2, 1, 2, 2, 3], [2, 3, 3]),
    ];
    for (i, (shape, size)) in cases.into_iter().enumerate() {
        for align in [false, true] {
            assert_grads(
                &format!("resize_trilinear {shape:?} -> {size:?} align={align}"),
                |v| v[0].resize_trilinear(size, align),
                &[randn(shape, 400 + i as u64)],
            );
        }
    }
}

#[test]
fn warp_with_samples_off_both_sides() {
    for (shape, seed) in [
        ([1, 2, 3, 7], 500u64),
        ([2, 1, 2, 5], 501),
        ([1, 3, 1, 1], 502),
    ] {
        let [n, _, h, w] = shape;
        let img = randn(&shape, seed);
        // Disparities from −3 to W + 2 push samples past both borders.
        let disp = uniform(&[n, 1, h, w], -3.0, w as f64 + 2.0, seed + 10);
        for sign in [1.0, -1.0] {
            assert_grads(
                &format!("warp {shape:?} sign {sign}"),
                |v| v[0].warp(&v[1], sign),
                &[img.clone(), disp.clone()],
            );
        }
    }
}

#[test]
fn warp_clamps_to_the_border() {
    let img = Tensor::from_vec(vec![1.0f64, 2.0, 4.0], &[1, 1, 1, 3]);
    let disp = Tensor::from_vec(vec![-5.0f64, 0.5, 7.0], &[1, 1, 1, 3]);
    assert_eq!(img.warp(&disp, 1.0).to_vec_f64(), vec![1.0, 3.0, 4.0]);
    assert_eq!(img.warp(&disp, -1.0).to_vec_f64(), vec![4.0, 1.5, 1.0]);
    let g = Tensor::ones(&[1, 1, 1, 3], DType::F64);
    // Clamped positions pass no gradient to the disparity.
    assert_eq!(
        img.warp_backward_disp(&disp, &g, 1.0).to_vec_f64(),
        vec![0.0, 2.0, 0.0]
    );
}

#[test]
fn cost_volume_both_views() {
    for (shape, levels) in [([1, 2, 3, 5], 3usize), ([2, 1, 2, 4], 6), ([1, 2, 2, 3], 1)] {
        let fl = randn(&shape, 600 + levels as u64);
        let fr = randn(&shape, 700 + levels as u64);
        for view in [View::Left, View::Right] {
            assert_grads(
                &format!("cost_volume {shape:?} levels {levels} {view:?}"),
                |v| v[0].cost_volume(&v[1], levels, view),
                &[fl.clone(), fr.clone()],
            );
        }
    }
}

#[test]
fn cost_volume_layout() {
    // F = 1, W = 3: left features 1 2 3, right features 10 20 30.
    let fl = Tensor::from_vec(vec![1.0f64, 2.0, 3.0], &[1, 1, 1, 3]);
    let fr = Tensor::from_vec(vec![10.0f64, 20.0, 30.0], &[1, 1, 1, 3]);
    let left = fl.cost_volume(&fr, 2, View::Left);
    assert_eq!(left.shape(), &[1, 2, 2, 1, 3]);
    assert_eq!(
        left.to_vec_f64(),
        vec![1.0, 2.0, 3.0, 0.0, 2.0, 3.0, 10.0, 20.0, 30.0, 0.0, 10.0, 20.0]
    );
    let right = fl.cost_volume(&fr, 2, View::Right);
    assert_eq!(
        right.to_vec_f64(),
        vec![10.0, 20.0, 30.0, 10.0, 20.0, 0.0, 1.0, 2.0, 3.0, 2.0, 3.0, 0.0]
    );
}

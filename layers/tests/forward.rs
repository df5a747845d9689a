//! Forward passes of the modules that wrap the kernels: each gives what its
//! op gives with the module's parameters; batch norm switches statistics
//! with the training flag and keeps its running ones; containers chain.

use autograd::Var;
use layers::{
    AvgPool2d, BatchNorm2d, BatchNorm3d, Conv2d, Conv3d, ConvTranspose3d, Forward, LeakyReLU,
    MaxPool2d, Module, ResizeBilinear, ResizeTrilinear, Sequential,
};
use tensor::{DType, Rng, Tensor};

fn input(shape: &[usize], seed: u64) -> Var {
    Var::constant(Tensor::randn(
        shape,
        0.0,
        1.0,
        DType::F32,
        &mut Rng::new(seed),
    ))
}

#[test]
fn convolutions_apply_their_parameters() {
    let mut rng = Rng::new(0);
    let c = Conv2d::new(3, 5, 3, 2, 2, 2, true, &mut rng);
    let x = input(&[2, 3, 9, 8], 1);
    let y = c.forward(&x);
    assert_eq!(y.shape(), [2, 5, 5, 4]);
    let want = x.conv2d(&c.weight, c.bias.as_ref(), [2, 2], [2, 2], [2, 2]);
    assert_eq!(y.value().to_vec_f64(), want.value().to_vec_f64());
    y.sum_all().backward().unwrap();
    assert!(c.weight.grad().is_some() && c.bias.as_ref().unwrap().grad().is_some());

    let c = Conv3d::new(2, 3, [3, 1, 3], 1, [1, 0, 1], 1, false, &mut rng);
    let x = input(&[1, 2, 4, 5, 6], 2);
    let y = c.forward(&x);
    assert_eq!(y.shape(), [1, 3, 4, 5, 6]);
    let want = x.conv3d(&c.weight, None, [1; 3], [1, 0, 1], [1; 3]);
    assert_eq!(y.value().to_vec_f64(), want.value().to_vec_f64());

    // SPEC §1's Deconv3d: stride 2, padding 1, output padding 1 doubles D, H, W.
    let c = ConvTranspose3d::new(4, 2, 3, 2, 1, 1, false, &mut rng);
    let y = c.forward(&input(&[1, 4, 2, 3, 4], 3));
    assert_eq!(y.shape(), [1, 2, 4, 6, 8]);
}

/// Per-channel mean and unbiased variance of an `N×C×…` tensor.
fn channel_stats(x: &Tensor) -> (Vec<f64>, Vec<f64>) {
    let (n, c) = (x.shape()[0], x.shape()[1]);
    let inner: usize = x.shape()[2..].iter().product();
    let v = x.to_vec_f64();
    let mut means = Vec::new();
    let mut vars = Vec::new();
    for ch in 0..c {
        let vals: Vec<f64> = (0..n)
            .flat_map(|i| v[(i * c + ch) * inner..(i * c + ch + 1) * inner].to_vec())
            .collect();
        let k = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / k;
        means.push(mean);
        vars.push(vals.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (k - 1.0));
    }
    (means, vars)
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= tol * (1.0 + y.abs()))
}

#[test]
fn batch_norm_training_updates_running_statistics() {
    let bn = BatchNorm2d::new(3);
    bn.to_dtype(DType::F64);
    let x = input(&[4, 3, 5, 2], 4);
    let x = Var::constant(x.value().to_dtype(DType::F64));
    let (mean, var) = channel_stats(&x.value());
    let y = bn.forward(&x);
    // Batch statistics normalise each channel to mean 0, variance ≈ 1.
    let (ym, _) = channel_stats(&y.value());
    assert!(close(&ym, &[0.0; 3], 1e-12), "{ym:?}");
    let rm: Vec<f64> = mean.iter().map(|m| 0.1 * m).collect();
    let rv: Vec<f64> = var.iter().map(|v| 0.9 + 0.1 * v).collect();
    assert!(close(&bn.running_mean.get().to_vec_f64(), &rm, 1e-12));
    assert!(close(&bn.running_var.get().to_vec_f64(), &rv, 1e-12));

    // Evaluation uses the running statistics and leaves them alone.
    bn.eval();
    let y = bn.forward(&x).value().to_vec_f64();
    let inner = 10;
    let xv = x.value().to_vec_f64();
    let want: Vec<f64> = xv
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let ch = (i / inner) % 3;
            (v - rm[ch]) / (rv[ch] + 1e-5).sqrt()
        })
        .collect();
    assert!(close(&y, &want, 1e-12));
    assert!(close(&bn.running_mean.get().to_vec_f64(), &rm, 1e-12));
}

#[test]
fn batch_norm_forwards_on_several_threads_each_update_the_statistics() {
    // The same batch every time, so the order of the updates does not
    // matter: after n of them the running mean is m·(1 − 0.9ⁿ). An update
    // lost to another thread's would leave it short of that.
    let bn = BatchNorm2d::new(2);
    bn.to_dtype(DType::F64);
    let x = Var::constant(input(&[4, 2, 32, 32], 6).value().to_dtype(DType::F64));
    let (threads, per_thread) = (4, 10);
    let start = std::sync::Barrier::new(threads as usize);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                start.wait();
                for _ in 0..per_thread {
                    bn.forward(&x);
                }
            });
        }
    });
    let (mean, _) = channel_stats(&x.value());
    let kept = 1.0 - 0.9f64.powi(threads * per_thread);
    let want: Vec<f64> = mean.iter().map(|m| m * kept).collect();
    let got = bn.running_mean.get().to_vec_f64();
    assert!(
        close(&got, &want, 1e-12),
        "running mean {got:?}, expected {want:?}"
    );
}

#[test]
#[should_panic(expected = "BatchNorm3d: expected a 5-D input")]
fn batch_norm_checks_the_input_rank() {
    BatchNorm3d::new(2).forward(&input(&[1, 2, 3, 3], 5));
}

#[test]
fn pooling_and_resizing_shapes() {
    let x = input(&[1, 2, 8, 12], 6);
    assert_eq!(MaxPool2d::new(3, 2, 1).forward(&x).shape(), [1, 2, 4, 6]);
    assert_eq!(
        AvgPool2d::new(5, 5, 0, true).forward(&x).shape(),
        [1, 2, 2, 3]
    );
    assert_eq!(
        AvgPool2d::new(5, 5, 0, false).forward(&x).shape(),
        [1, 2, 1, 2]
    );
    let r = ResizeBilinear::new([16, 5], false).forward(&x);
    assert_eq!(r.shape(), [1, 2, 16, 5]);
    assert_eq!(
        r.value().to_vec_f64(),
        x.resize_bilinear([16, 5], false).value().to_vec_f64()
    );
    let v = input(&[1, 1, 2, 3, 4], 7);
    assert_eq!(
        ResizeTrilinear::new([8, 6, 8], true).forward(&v).shape(),
        [1, 1, 8, 6, 8]
    );
}

#[test]
fn sequential_names_children_by_position_and_chains_them() {
    let mut rng = Rng::new(1);
    let s = Sequential::new()
        .with(Conv2d::new(2, 3, 3, 1, 1, 1, true, &mut rng))
        .with(LeakyReLU::new(0.2))
        .with(BatchNorm2d::new(3));
    assert_eq!(s.len(), 3);
    let names: Vec<String> = s.named_params().into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, ["0.weight", "0.bias", "2.weight", "2.bias"]);
    let bufs: Vec<String> = s.named_buffers().into_iter().map(|(n, _)| n).collect();
    assert_eq!(bufs, ["2.running_mean", "2.running_var"]);

    // eval reaches the batch norm inside: running statistics (0, 1), so
    // the last child scales by 1/√(1 + eps).
    s.eval();
    let x = input(&[1, 2, 4, 4], 8);
    let y = Forward::forward(&s, &x).value().to_vec_f64();
    let h = s.get(1).unwrap().forward(&s.get(0).unwrap().forward(&x));
    let want: Vec<f64> = h
        .value()
        .to_vec_f64()
        .iter()
        .map(|v| v / (1.0f64 + 1e-5).sqrt())
        .collect();
    assert!(close(&y, &want, 1e-6));
    let (_, rv) = s.named_buffers().remove(1);
    assert_eq!(
        rv.get().to_vec_f64(),
        [1.0; 3],
        "eval left the statistics alone"
    );
}

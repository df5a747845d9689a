//! Median GPU times of the reduction, shape, softmax, matmul and Adam
//! kernels on model-sized f32 tensors, with the memory traffic they imply.
//! Run with `--features cuda` on a machine with a GPU.

#[cfg(not(feature = "cuda"))]
fn main() {
    eprintln!("cuda_ops_timing: build with `--features cuda`");
    std::process::exit(2);
}

#[cfg(feature = "cuda")]
fn main() {
    use std::time::Instant;
    use tensor::cuda::CudaDevice;
    use tensor::{DType, Device, Rng, Tensor};

    if !tensor::cuda::available() {
        eprintln!("cuda_ops_timing: no CUDA driver or GPU");
        std::process::exit(2);
    }
    let dev = CudaDevice::get(0).expect("cuda:0");
    let gpu = Device::Cuda(0);
    let mut rng = Rng::new(1);
    let mut rand = |shape: &[usize]| {
        Tensor::rand_uniform(shape, -1.0, 1.0, DType::F32, &mut rng).to_device(gpu)
    };
    // Median of 20 runs after 3 warm-up runs, in ms.
    let time = |f: &mut dyn FnMut() -> Tensor| -> f64 {
        let mut ts = Vec::new();
        for i in 0..23 {
            dev.synchronize();
            let t0 = Instant::now();
            let y = f();
            dev.synchronize();
            if i >= 3 {
                ts.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            drop(y);
        }
        ts.sort_by(f64::total_cmp);
        ts[ts.len() / 2]
    };
    let report = |what: &str, ms: f64, bytes: f64| {
        println!("{what:<48} {ms:8.3} ms  {:7.1} GB/s", bytes / ms / 1e6);
    };
    let f = 4.0; // bytes per f32

    let x = rand(&[10_000_000]);
    report("sum_all 10M", time(&mut || x.sum_all()), 1e7 * f);
    report("mean_all 10M", time(&mut || x.mean_all()), 1e7 * f);
    let x = rand(&[4, 32, 128, 256]);
    let n = x.numel() as f64;
    report(
        "sum_to_shape 4x32x128x256 -> 1x32x1x1",
        time(&mut || x.sum_to_shape(&[1, 32, 1, 1])),
        n * f,
    );
    report(
        "sum dim 0 of 4x32x128x256",
        time(&mut || x.sum(&[0], false)),
        n * f * 1.25,
    );
    report(
        "max dim -1 of 4x32x128x256",
        time(&mut || x.max(&[-1], false)),
        n * f,
    );
    report(
        "argmax dim 1 of 4x32x128x256",
        time(&mut || x.argmax(1, false)),
        n * f,
    );
    report(
        "permute NCHW->NHWC 4x32x128x256",
        time(&mut || x.permute(&[0, 2, 3, 1])),
        2.0 * n * f,
    );
    report(
        "permute NHWC->NCHW",
        time(&mut || x.permute(&[0, 3, 1, 2])),
        2.0 * n * f,
    );
    report(
        "narrow dim 3 (half)",
        time(&mut || x.narrow(3, 64, 128)),
        n * f,
    );
    report("flip dim 3", time(&mut || x.flip(&[3])), 2.0 * n * f);
    report(
        "pad H,W by 2 (replicate)",
        time(&mut || {
            x.pad(
                &[(0, 0), (0, 0), (2, 2), (2, 2)],
                tensor::PadMode::Replicate,
            )
        }),
        2.0 * n * f,
    );
    report(
        "cat dim 1 of two",
        time(&mut || Tensor::cat(&[&x, &x], 1)),
        4.0 * n * f,
    );
    let m = rand(&[4096, 4096]);
    report(
        "transpose 4096x4096",
        time(&mut || m.transpose(0, 1)),
        2.0 * 4096.0 * 4096.0 * f,
    );
    for shape in [[1usize, 48, 64, 128], [1, 48, 256, 512], [1, 192, 256, 512]] {
        let c = rand(&shape);
        let g = rand(&shape);
        let n = c.numel() as f64;
        let y = c.softmax(1);
        report(
            &format!("softmax dim 1 of {shape:?}"),
            time(&mut || c.softmax(1)),
            3.0 * n * f,
        );
        report(
            &format!("softmax_backward dim 1 of {shape:?}"),
            time(&mut || y.softmax_backward(&g, 1)),
            5.0 * n * f,
        );
    }
    let r = rand(&[65536, 100]);
    report(
        "log_softmax dim -1 of 65536x100",
        time(&mut || r.log_softmax(-1)),
        3.0 * 6553600.0 * f,
    );
    for k in [512usize, 2048, 4096] {
        let a = rand(&[k, k]);
        let b = rand(&[k, k]);
        let ms = time(&mut || a.matmul(&b));
        println!(
            "{:<48} {ms:8.3} ms  {:7.1} TFLOP/s",
            format!("matmul {k}^3"),
            2.0 * (k as f64).powi(3) / ms / 1e9
        );
    }
    let p = rand(&[10_000_000]);
    let g = rand(&[10_000_000]);
    let mut mm = p.zeros_like();
    let mut vv = p.zeros_like();
    let mut step = 0;
    let ms = time(&mut || {
        step += 1;
        tensor::adam_update(&p, &g, &mut mm, &mut vv, step, 1e-3, 0.9, 0.999, 1e-8)
    });
    report("adam 10M parameters", ms, 7.0 * 1e7 * f);
}

//! Peak memory of the first conv3d case of issue 3 (1×64×48×64×128 input,
//! 32×64×3×3×3 weight, f32): its forward must allocate at most twice its
//! input plus output size beyond the output itself. A counting global
//! allocator records the peak of live heap bytes during the call; this
//! binary holds this one test so nothing else allocates meanwhile. The
//! result is also spot-checked against direct sums, since the benchmarks
//! run this shape and nothing else checks values at this size.

use autograd::Var;
use tensor::heap::{self, CountingAlloc};
use tensor::{DType, Rng, Tensor};

#[global_allocator]
static HEAP: CountingAlloc = CountingAlloc;

/// Peak heap bytes allocated by `f` beyond what was live before it.
fn peak_during<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = heap::live_bytes();
    heap::reset_peak();
    let r = f();
    (r, heap::peak_bytes() - before)
}

#[test]
fn conv3d_forward_scratch_is_bounded() {
    let mut rng = Rng::new(0);
    let x = Tensor::randn(&[1, 64, 48, 64, 128], 0.0, 1.0, DType::F32, &mut rng);
    let w = Tensor::randn(&[32, 64, 3, 3, 3], 0.0, 0.1, DType::F32, &mut rng);
    // Start the thread pool and run one GEMM on each of its threads first:
    // faer's GEMM keeps a packing buffer per thread for the life of the
    // thread (reserved once, sized from the L3 size the CPU reports), which
    // is not memory this call allocates.
    let warm = || {
        let n = 256; // large enough for faer's blocked kernel
        let one = vec![1f32; n * n];
        let mut c = vec![0f32; n * n];
        tensor::gemm(n, n, n, &one, false, &one, false, &mut c, false, false);
    };
    let (_, reserved) = peak_during(|| rayon::broadcast(|_| warm()));
    println!(
        "faer's per-thread GEMM buffers, {} threads: {:.1} MiB reserved",
        rayon::current_num_threads(),
        reserved as f64 / (1 << 20) as f64
    );

    let bytes = |t: &Tensor| t.numel() * t.dtype().size_in_bytes();
    let budget = |y: &Tensor| 2 * (bytes(&x) + bytes(y));
    let mib = |b: usize| b as f64 / (1 << 20) as f64;

    let (y, peak) = peak_during(|| x.conv3d(&w, None, [1; 3], [1; 3], [1; 3]));
    let extra = peak - bytes(&y);
    println!(
        "conv3d forward: input {:.1} MiB, output {:.1} MiB, peak allocated {:.1} MiB, beyond the output {:.2} MiB (budget {:.1} MiB)",
        mib(bytes(&x)),
        mib(bytes(&y)),
        mib(peak),
        mib(extra),
        mib(budget(&y))
    );
    assert!(
        extra <= budget(&y),
        "conv3d forward allocated {extra} bytes beyond its output"
    );
    spot_check(&x, &w, &y);

    // Through autograd, recording the op for a backward pass.
    let (xv, wv) = (Var::param(x.clone()), Var::param(w.clone()));
    let (yv, peak) = peak_during(|| xv.conv3d(&wv, None, [1; 3], [1; 3], [1; 3]));
    let extra = peak - bytes(&yv.value());
    println!(
        "autograd conv3d forward: peak allocated {:.1} MiB, beyond the output {:.2} MiB",
        mib(peak),
        mib(extra)
    );
    assert!(
        extra <= budget(&y),
        "Var::conv3d allocated {extra} bytes beyond its output"
    );
}

/// Compare sampled outputs of a stride-1, padding-1 3×3×3 convolution with
/// direct sums in f64.
fn spot_check(x: &Tensor, w: &Tensor, y: &Tensor) {
    let (xs, ws, ys) = (
        x.as_slice::<f32>(),
        w.as_slice::<f32>(),
        y.as_slice::<f32>(),
    );
    let [_, ci, d, h, wd] = x.shape().try_into().unwrap();
    let co = w.shape()[0];
    let mut rng = Rng::new(7);
    for _ in 0..300 {
        let pick = |n: usize, rng: &mut Rng| ((rng.next_f64() * n as f64) as usize).min(n - 1);
        let (o, z, yy, xx) = (
            pick(co, &mut rng),
            pick(d, &mut rng),
            pick(h, &mut rng),
            pick(wd, &mut rng),
        );
        let (mut sum, mut mag) = (0f64, 0f64);
        for c in 0..ci {
            for k in 0..27 {
                let (iz, iy, ix) = (z + k / 9, yy + k / 3 % 3, xx + k % 3);
                if iz == 0 || iy == 0 || ix == 0 || iz > d || iy > h || ix > wd {
                    continue;
                }
                let xv = xs[((c * d + iz - 1) * h + iy - 1) * wd + ix - 1] as f64;
                let t = xv * ws[(o * ci + c) * 27 + k] as f64;
                sum += t;
                mag += t.abs();
            }
        }
        let got = ys[((o * d + z) * h + yy) * wd + xx] as f64;
        assert!(
            (got - sum).abs() <= 1e-5 * mag,
            "y[0, {o}, {z}, {yy}, {xx}] = {got}, direct sum {sum}"
        );
    }
}

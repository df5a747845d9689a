//! Matrix products through cuBLAS against the CPU (faer).
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand};
use tensor::{DType, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

/// Both sides sum k products in their own order; the error of an f32 dot
/// product of length k grows like √k·ε. TF32 (10-bit mantissa) would miss
/// this by two orders of magnitude, so the f32 bound also checks that
/// cuBLAS runs in strict FP32.
fn tol(dt: DType, k: usize) -> f64 {
    let eps = match dt {
        DType::F32 => 1.2e-7,
        DType::F64 => 2.3e-16,
    };
    (8.0 * (k as f64).sqrt() * eps).max(if dt == DType::F32 { 1e-6 } else { 1e-14 })
}

#[test]
fn matmul_matches_cpu() {
    let Some(dev) = gpu() else { return };
    // (a shape, b shape, ta, tb)
    let cases: &[(&[usize], &[usize], bool, bool)] = &[
        (&[3, 4], &[4, 5], false, false),
        (&[4, 3], &[4, 5], true, false),
        (&[3, 4], &[5, 4], false, true),
        (&[4, 3], &[5, 4], true, true),
        (&[2, 3, 4], &[2, 4, 5], false, false),
        // batch broadcasting: one side shared, and [2, 1] against [3]
        (&[2, 3, 4], &[4, 5], false, false),
        (&[3, 4], &[6, 4, 5], false, false),
        (&[2, 1, 3, 4], &[3, 4, 5], false, false),
        (&[2, 1, 4, 3], &[3, 5, 4], true, true),
        (&[1, 3, 4], &[2, 4, 5], false, false),
        // big enough for cuBLAS's blocked kernels and a long k
        (&[130, 1000], &[1000, 70], false, false),
        (&[1000, 130], &[70, 1000], true, true),
        (&[8, 64, 256], &[8, 256, 96], false, false),
        // vectors and empty sizes
        (&[1, 7], &[7, 1], false, false),
        (&[0, 4], &[4, 5], false, false),
        (&[3, 0], &[0, 5], false, false),
        (&[0, 3, 4], &[4, 2], false, false),
    ];
    for dt in DTYPES {
        for (i, (sa, sb, ta, tb)) in cases.iter().enumerate() {
            let a = rand(sa, dt, 1000 + i as u64);
            let b = rand(sb, dt, 1100 + i as u64);
            let k = if *ta {
                sa[sa.len() - 2]
            } else {
                sa[sa.len() - 1]
            };
            let cpu = a.matmul_t(&b, *ta, *tb);
            let cuda = a.to_device(dev).matmul_t(&b.to_device(dev), *ta, *tb);
            assert_eq!(cuda.device(), dev);
            assert_close(
                &format!(
                    "matmul {sa:?}{} × {sb:?}{} {dt}",
                    if *ta { "ᵀ" } else { "" },
                    if *tb { "ᵀ" } else { "" }
                ),
                &cpu,
                &cuda,
                tol(dt, k),
            );
        }
        let a = rand(&[5, 6], dt, 1);
        let b = rand(&[6, 2], dt, 2);
        assert_close(
            "matmul",
            &a.matmul(&b),
            &a.to_device(dev).matmul(&b.to_device(dev)),
            tol(dt, 6),
        );
    }
}

#[test]
fn matmul_refuses_mixed_devices() {
    let Some(dev) = gpu() else { return };
    let a = rand(&[2, 3], DType::F32, 1);
    let g = a.to_device(dev);
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        g.matmul(&Tensor::zeros(&[3, 2], DType::F32))
    }));
    let msg = *r.expect_err("must panic").downcast::<String>().unwrap();
    assert!(msg.contains("matmul") && msg.contains("cuda"), "{msg}");
}

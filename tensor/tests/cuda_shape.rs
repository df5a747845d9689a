//! Shape operations on CUDA against their CPU twins. They copy values, so
//! results must be exact (the gradients of index_select and replicate pad
//! add in the CPU's order, so they are exact too).
#![cfg(feature = "cuda")]

mod common;

use common::{assert_close, gpu, rand};
use tensor::{DType, Device, PadMode, Tensor};

const DTYPES: [DType; 2] = [DType::F32, DType::F64];

fn same(what: &str, cpu: &Tensor, cuda: &Tensor, dev: Device) {
    assert_eq!(cuda.device(), dev, "{what}: result left the GPU");
    assert_close(what, cpu, cuda, 0.0);
}

#[test]
fn permute_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let cases: &[(&[usize], &[usize])] = &[
        (&[2, 3, 4], &[0, 2, 1]),
        (&[2, 3, 4], &[2, 0, 1]),
        (&[2, 3, 4], &[1, 0, 2]),
        (&[2, 3, 4, 5], &[0, 2, 3, 1]),
        (&[2, 3, 4, 5], &[3, 2, 1, 0]),
        // tiled: N×C×H×W ↔ N×H×W×C, big enough for full and partial tiles
        (&[2, 48, 33, 70], &[0, 2, 3, 1]),
        (&[2, 33, 70, 48], &[0, 3, 1, 2]),
        (&[100, 200], &[1, 0]),
        (&[3, 17, 1, 100, 40], &[0, 4, 2, 3, 1]),
        // a long contiguous last dim stays last (row copies)
        (&[4, 5, 300], &[1, 0, 2]),
        // size-1 and size-0 dims
        (&[1, 5, 1, 7], &[3, 2, 1, 0]),
        (&[0, 5, 7], &[2, 1, 0]),
        (&[6], &[0]),
    ];
    for dt in DTYPES {
        for (i, (shape, perm)) in cases.iter().enumerate() {
            let x = rand(shape, dt, 200 + i as u64);
            same(
                &format!("permute {shape:?} {perm:?} {dt}"),
                &x.permute(perm),
                &x.to_device(dev).permute(perm),
                dev,
            );
        }
        let x = rand(&[3, 40, 50], dt, 9);
        same(
            "transpose",
            &x.transpose(-1, -2),
            &x.to_device(dev).transpose(-1, -2),
            dev,
        );
    }
}

#[test]
fn views_stay_on_the_gpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let x = rand(&[2, 3, 4], dt, 1);
        let g = x.to_device(dev);
        same("reshape", &x.reshape(&[6, 4]), &g.reshape(&[6, 4]), dev);
        same(
            "reshape_infer",
            &x.reshape_infer(&[-1, 2]),
            &g.reshape_infer(&[-1, 2]),
            dev,
        );
        same("unsqueeze", &x.unsqueeze(1), &g.unsqueeze(1), dev);
        same(
            "squeeze",
            &x.unsqueeze(3).squeeze(3),
            &g.unsqueeze(3).squeeze(3),
            dev,
        );
        assert!(g.reshape(&[24]).same_storage(&g));
    }
}

#[test]
fn narrow_index_select_and_flip_match_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let x = rand(&[4, 5, 130], dt, 2);
        let g = x.to_device(dev);
        for (d, start, len) in [
            (0, 1, 2),
            (1, 0, 5),
            (1, 2, 1),
            (2, 3, 100),
            (2, 129, 1),
            (-1, 5, 0),
        ] {
            same(
                &format!("narrow {d} {start} {len} {dt}"),
                &x.narrow(d, start, len),
                &g.narrow(d, start, len),
                dev,
            );
        }
        for (d, idx) in [
            (0, vec![3, 0, 0, 2]),
            (1, vec![4]),
            (2, vec![129, 0, 64, 64, 1]),
            (1, vec![]),
        ] {
            same(
                &format!("index_select {d} {idx:?} {dt}"),
                &x.index_select(d, &idx),
                &g.index_select(d, &idx),
                dev,
            );
        }
        for dims in [vec![0], vec![2], vec![0, 1, 2], vec![-2], vec![]] {
            same(
                &format!("flip {dims:?} {dt}"),
                &x.flip(&dims),
                &g.flip(&dims),
                dev,
            );
        }
        let e = rand(&[3, 0, 2], dt, 3);
        same(
            "flip empty",
            &e.flip(&[0, 1]),
            &e.to_device(dev).flip(&[0, 1]),
            dev,
        );
    }
}

#[test]
fn index_add_into_matches_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        // Repeated indices: several rows add into one.
        let cases: &[(&[usize], isize, Vec<usize>, usize)] = &[
            (&[3, 5, 7], 1, vec![0, 2, 2, 4, 2], 6),
            (&[4, 9], 0, vec![1, 1, 1, 0], 3),
            (
                &[2, 3, 100],
                -1,
                (0..100).map(|i| (i * 7) % 13).collect(),
                13,
            ),
            (&[2, 0, 4], 1, vec![], 3),
        ];
        for (i, (shape, d, idx, size)) in cases.iter().enumerate() {
            let g = rand(shape, dt, 300 + i as u64);
            same(
                &format!("index_add {shape:?} {d} {dt}"),
                &g.index_add_into(*d, idx, *size),
                &g.to_device(dev).index_add_into(*d, idx, *size),
                dev,
            );
        }
    }
}

#[test]
fn cat_and_stack_match_cpu() {
    let Some(dev) = gpu() else { return };
    for dt in DTYPES {
        let a = rand(&[2, 3, 4], dt, 4);
        let b = rand(&[2, 5, 4], dt, 5);
        let (ga, gb) = (a.to_device(dev), b.to_device(dev));
        same(
            "cat 1",
            &Tensor::cat(&[&a, &b, &a], 1),
            &Tensor::cat(&[&ga, &gb, &ga], 1),
            dev,
        );
        same(
            "cat 0",
            &Tensor::cat(&[&a, &a], 0),
            &Tensor::cat(&[&ga, &ga], 0),
            dev,
        );
        same(
            "cat -1",
            &Tensor::cat(&[&a, &a], -1),
            &Tensor::cat(&[&ga, &ga], -1),
            dev,
        );
        same(
            "cat one",
            &Tensor::cat(&[&b], 1),
            &Tensor::cat(&[&gb], 1),
            dev,
        );
        for d in 0..=3 {
            same(
                &format!("stack {d} {dt}"),
                &Tensor::stack(&[&a, &a, &a], d),
                &Tensor::stack(&[&ga, &ga, &ga], d),
                dev,
            );
        }
        // Mixed devices are refused, naming both.
        let r =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| Tensor::cat(&[&ga, &a], 1)));
        let msg = *r
            .expect_err("cat across devices must panic")
            .downcast::<String>()
            .unwrap();
        assert!(msg.contains("cpu") && msg.contains("cuda"), "{msg}");
        // An empty part.
        let c = rand(&[2, 0, 4], dt, 6);
        same(
            "cat empty part",
            &Tensor::cat(&[&a, &c, &b], 1),
            &Tensor::cat(&[&ga, &c.to_device(dev), &gb], 1),
            dev,
        );
    }
}

#[test]
fn pad_and_its_gradient_match_cpu() {
    let Some(dev) = gpu() else { return };
    type Case<'a> = (&'a [usize], &'a [(usize, usize)]);
    let cases: &[Case] = &[
        (&[2, 3, 4, 5], &[(0, 0), (0, 0), (1, 2), (3, 1)]),
        (&[2, 3, 4, 5], &[(1, 0), (0, 2), (0, 0), (0, 0)]),
        (&[1, 1, 1], &[(2, 3), (1, 1), (0, 4)]),
        (&[3, 70], &[(0, 0), (5, 7)]),
        (&[4], &[(0, 0)]),
    ];
    for dt in DTYPES {
        for (i, (shape, pads)) in cases.iter().enumerate() {
            let x = rand(shape, dt, 400 + i as u64);
            let gx = x.to_device(dev);
            for mode in [PadMode::Zeros, PadMode::Replicate] {
                let cpu = x.pad(pads, mode);
                let cuda = gx.pad(pads, mode);
                same(
                    &format!("pad {shape:?} {pads:?} {mode:?} {dt}"),
                    &cpu,
                    &cuda,
                    dev,
                );
                let g = rand(cpu.shape(), dt, 500 + i as u64);
                same(
                    &format!("pad_backward {shape:?} {pads:?} {mode:?} {dt}"),
                    &g.pad_backward(shape, pads, mode),
                    &g.to_device(dev).pad_backward(shape, pads, mode),
                    dev,
                );
            }
        }
        // Zero padding of an empty tensor: all zeros.
        let e = rand(&[2, 0], dt, 7);
        same(
            "pad empty",
            &e.pad(&[(1, 0), (1, 1)], PadMode::Zeros),
            &e.to_device(dev).pad(&[(1, 0), (1, 1)], PadMode::Zeros),
            dev,
        );
    }
}

#[test]
fn broadcast_to_matches_cpu() {
    let Some(dev) = gpu() else { return };
    let cases: &[(&[usize], &[usize])] = &[
        (&[3, 1], &[3, 4]),
        (&[4], &[2, 3, 4]),
        (&[1, 3, 1, 1], &[2, 3, 40, 50]),
        (&[2, 1, 5], &[2, 7, 5]),
        (&[1], &[0, 3]),
        (&[2, 3], &[2, 3]),
    ];
    for dt in DTYPES {
        for (i, (from, to)) in cases.iter().enumerate() {
            let x = rand(from, dt, 600 + i as u64);
            same(
                &format!("broadcast_to {from:?} -> {to:?} {dt}"),
                &x.broadcast_to(to),
                &x.to_device(dev).broadcast_to(to),
                dev,
            );
        }
    }
}

//! `infer` and `eval` on the GPU: the network that `--device cuda` loads
//! (through `RunFlags`, as both programs do) lives on the GPU, and its maps
//! and figures agree with the CPU's within the golden README's float32
//! rule for the whole model (1e-3 relative). Skips without a GPU.
#![cfg(feature = "cuda")]

mod support;

use std::collections::BTreeMap;

use dispsegnet::cli::RunFlags;
use dispsegnet::data::{KittiDataset, Split};
use dispsegnet::evaluate::{evaluate, model_device, predict};
use dispsegnet::model::{DispSegNet, Preset};
use dispsegnet::settings::Precision;
use support::batch_norm::randomise_batch_norms;
use support::gpu::gpu;
use tensor::{DType, Device, Rng, Tensor};

/// The float32 rule of the golden README for the whole model's outputs.
const RTOL: f64 = 1e-3;

/// ‖a − b‖ / ‖a‖.
fn rel_error(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.shape(), b.shape());
    let (a, b) = (a.to_vec_f64(), b.to_vec_f64());
    let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
    let norm: f64 = a.iter().map(|x| x * x).sum();
    (diff / norm).sqrt()
}

#[test]
fn infer_and_eval_on_the_gpu_match_the_cpu() {
    let Some(dev) = gpu() else { return };
    let dir = support::temp_dir("cuda-programs");
    let ckpt = dir.join("tiny.safetensors");
    let model = DispSegNet::preset(Preset::Tiny, 5);
    randomise_batch_norms(&model, 3);
    let meta = BTreeMap::from([("preset".to_string(), "tiny".to_string())]);
    layers::checkpoint::save(&ckpt, &model, None, &meta).unwrap();

    let flags = |device| RunFlags {
        device,
        precision: Some(Precision::Fp32),
    };
    let load = |device| {
        let f = flags(device);
        f.apply().unwrap();
        f.load_model(&ckpt, None).unwrap()
    };
    let (cpu, gpu) = (load(Device::Cpu), load(dev));
    assert_eq!(model_device(&cpu), Device::Cpu);
    assert_eq!(model_device(&gpu), dev, "--device cuda loads onto the GPU");

    // infer: one pair, every output map.
    let mut rng = Rng::new(9);
    let mut image = || Tensor::rand_uniform(&[1, 3, 64, 128], -1.0, 1.0, DType::F32, &mut rng);
    let (left, right) = (image(), image());
    let (a, b) = (predict(&cpu, &left, &right), predict(&gpu, &left, &right));
    for ((name, x), (_, y)) in a.raw.iter().zip(&b.raw) {
        assert_eq!(y.device(), Device::Cpu, "{name} comes back to the host");
        let e = rel_error(x, y);
        assert!(
            e <= RTOL,
            "infer {name}: GPU differs from CPU by {e:.3e} (relative), more than {RTOL:e}"
        );
    }
    let same_class = a
        .classes()
        .iter()
        .zip(b.classes())
        .filter(|(x, y)| **x == *y)
        .count();
    assert!(
        same_class as f64 >= 0.99 * a.classes().len() as f64,
        "infer: the GPU's segmentation differs from the CPU's on {} of {} pixels",
        a.classes().len() - same_class,
        a.classes().len()
    );

    // eval: the figures over three generated pairs.
    let data = support::tiny_kitti(&dir.join("data"), 3, 64, 128);
    let ds = KittiDataset::open(&data, Split::All).unwrap();
    let figures = |m: &DispSegNet| evaluate(m, &ds, 0..3, true, |_, _| Ok(())).unwrap();
    let (fa, fb) = (figures(&cpu), figures(&gpu));
    let (epe_cpu, epe_gpu) = (fa.raw.epe.unwrap(), fb.raw.epe.unwrap());
    let (d1_cpu, d1_gpu) = (fa.raw.d1_all.unwrap(), fb.raw.d1_all.unwrap());
    assert!(
        (epe_cpu - epe_gpu).abs() <= RTOL * epe_cpu,
        "eval: EPE {epe_cpu} px on the CPU, {epe_gpu} on the GPU"
    );
    // A pixel whose error sits at D1's threshold may fall either side: at
    // most 0.1 % of the pixels.
    assert!(
        (d1_cpu - d1_gpu).abs() <= 0.1,
        "eval: D1-all {d1_cpu} % on the CPU, {d1_gpu} % on the GPU"
    );
    eprintln!("eval on the GPU against the CPU: EPE {epe_gpu} / {epe_cpu} px, D1-all {d1_gpu} / {d1_cpu} %");
    let _ = std::fs::remove_dir_all(&dir);
}

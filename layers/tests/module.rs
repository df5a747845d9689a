//! Module trees: dotted names, children of composite modules, train/eval
//! reaching every child, dtype conversion, and PyTorch's default init.

use layers::{
    impl_module, join, BatchNorm2d, Buffer, Conv2d, Conv3d, ConvTranspose3d, Module, Var,
};
use tensor::{DType, Rng};

/// conv → batch-norm, as SPEC §1's "CB".
struct Cb {
    conv: Conv2d,
    bn: BatchNorm2d,
}
impl_module!(Cb { conv, bn });

fn cb(cin: usize, cout: usize, k: usize, rng: &mut Rng) -> Cb {
    Cb {
        conv: Conv2d::new(cin, cout, k, 1, k / 2, 1, false, rng),
        bn: BatchNorm2d::new(cout),
    }
}

/// A block with an optional child under a name other than its field's.
struct Block {
    a: Cb,
    shortcut: Option<Cb>,
}
impl_module!(Block { a, shortcut => "down" });

/// A hand-written composite, as a user would write one without the macro.
struct Net {
    blocks: Vec<Block>,
    head: Conv2d,
}
impl Module for Net {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        self.blocks.visit_params(&join(prefix, "layer1"), f);
        self.head.visit_params(&join(prefix, "head"), f);
    }
    fn visit_buffers(&self, prefix: &str, f: &mut dyn FnMut(&str, &Buffer)) {
        self.blocks.visit_buffers(&join(prefix, "layer1"), f);
        self.head.visit_buffers(&join(prefix, "head"), f);
    }
    fn set_training(&self, training: bool) {
        self.blocks.set_training(training);
        self.head.set_training(training);
    }
}

fn net(rng: &mut Rng) -> Net {
    Net {
        blocks: vec![
            Block {
                a: cb(3, 4, 3, rng),
                shortcut: Some(cb(3, 4, 1, rng)),
            },
            Block {
                a: cb(4, 4, 3, rng),
                shortcut: None,
            },
        ],
        head: Conv2d::new(4, 2, 1, 1, 0, 1, true, rng),
    }
}

fn names_and_shapes(m: &dyn Module) -> Vec<String> {
    let mut out = Vec::new();
    m.visit_params("", &mut |n, p| out.push(format!("{n} {:?}", p.shape())));
    m.visit_buffers("", &mut |n, b| {
        out.push(format!("{n} {:?}", b.get().shape()))
    });
    out
}

#[test]
fn composite_modules_name_children_like_pytorch() {
    let mut rng = Rng::new(0);
    let m = net(&mut rng);
    let want = [
        "layer1.0.a.conv.weight [4, 3, 3, 3]",
        "layer1.0.a.bn.weight [4]",
        "layer1.0.a.bn.bias [4]",
        "layer1.0.down.conv.weight [4, 3, 1, 1]",
        "layer1.0.down.bn.weight [4]",
        "layer1.0.down.bn.bias [4]",
        "layer1.1.a.conv.weight [4, 4, 3, 3]",
        "layer1.1.a.bn.weight [4]",
        "layer1.1.a.bn.bias [4]",
        "head.weight [2, 4, 1, 1]",
        "head.bias [2]",
        "layer1.0.a.bn.running_mean [4]",
        "layer1.0.a.bn.running_var [4]",
        "layer1.0.down.bn.running_mean [4]",
        "layer1.0.down.bn.running_var [4]",
        "layer1.1.a.bn.running_mean [4]",
        "layer1.1.a.bn.running_var [4]",
    ];
    assert_eq!(names_and_shapes(&m), want);
    assert_eq!(m.num_params(), 4 * 27 + 8 + 4 * 3 + 8 + 4 * 36 + 8 + 8 + 2);
    // A prefix lands in front of every name.
    let mut first = String::new();
    m.visit_params("model", &mut |n, _| {
        if first.is_empty() {
            first = n.to_string();
        }
    });
    assert_eq!(first, "model.layer1.0.a.conv.weight");
    // The state dict holds parameters and buffers.
    let sd = m.state_dict();
    assert_eq!(sd.len(), want.len());
    assert!(sd.contains_key("layer1.1.a.bn.running_var"));
}

#[test]
fn train_and_eval_reach_every_child() {
    let mut rng = Rng::new(2);
    let m = net(&mut rng);
    let flags = |m: &Net| {
        let mut v = Vec::new();
        for b in &m.blocks {
            v.push(b.a.bn.is_training());
            if let Some(d) = &b.shortcut {
                v.push(d.bn.is_training());
            }
        }
        v
    };
    assert_eq!(flags(&m), [true; 3], "modules start in training mode");
    m.eval();
    assert_eq!(flags(&m), [false; 3]);
    m.train();
    assert_eq!(flags(&m), [true; 3]);
}

#[test]
fn to_dtype_converts_every_tensor() {
    let mut rng = Rng::new(3);
    let m = net(&mut rng);
    let before = m.state_dict();
    m.to_dtype(DType::F64);
    for (name, t) in m.state_dict() {
        assert_eq!(t.dtype(), DType::F64, "{name}");
        assert_eq!(t.to_vec_f64(), before[&name].to_vec_f64(), "{name}");
    }
    m.to_device(tensor::Device::Cpu);
    assert_eq!(m.state_dict()["head.bias"].dtype(), DType::F64);
}

/// Every value inside (−b, b), the extremes near ±b, and mean and variance
/// of a uniform law.
fn check_uniform(name: &str, values: &[f64], b: f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    assert!(
        lo >= -b && hi < b,
        "{name}: values in [{lo}, {hi}], bound {b}"
    );
    assert!(
        lo < -0.95 * b && hi > 0.95 * b,
        "{name}: [{lo}, {hi}] does not fill ±{b}"
    );
    let sd_mean = b / (3.0 * n).sqrt();
    assert!(mean.abs() < 5.0 * sd_mean, "{name}: mean {mean}");
    let want_var = b * b / 3.0;
    assert!(
        (var / want_var - 1.0).abs() < 0.05,
        "{name}: variance {var}, expected {want_var}"
    );
}

#[test]
fn init_matches_pytorch_defaults() {
    let mut rng = Rng::new(4);
    // Conv2d: fan_in = in · kH · kW.
    let c = Conv2d::new(16, 64, 3, 1, 1, 1, true, &mut rng);
    let b = 1.0 / (16.0f64 * 9.0).sqrt();
    check_uniform("conv2d.weight", &c.weight.value().to_vec_f64(), b);
    let bias = c.bias.as_ref().unwrap().value().to_vec_f64();
    assert!(bias.iter().all(|v| v.abs() < b), "conv2d.bias beyond ±{b}");

    let c = Conv3d::new(8, 32, 3, 1, 1, 1, false, &mut rng);
    assert!(c.bias.is_none());
    check_uniform(
        "conv3d.weight",
        &c.weight.value().to_vec_f64(),
        1.0 / (8.0f64 * 27.0).sqrt(),
    );

    // ConvTranspose3d: weight in × out × k…, fan_in = out · ∏k.
    let c = ConvTranspose3d::new(32, 16, 3, 2, 1, 1, true, &mut rng);
    assert_eq!(c.weight.shape(), [32, 16, 3, 3, 3]);
    let b = 1.0 / (16.0f64 * 27.0).sqrt();
    check_uniform("conv_transpose3d.weight", &c.weight.value().to_vec_f64(), b);
    let bias = c.bias.as_ref().unwrap().value().to_vec_f64();
    assert_eq!(bias.len(), 16);
    assert!(bias.iter().all(|v| v.abs() < b));

    let bn = BatchNorm2d::new(5);
    assert_eq!(bn.weight.value().to_vec_f64(), [1.0; 5]);
    assert_eq!(bn.bias.value().to_vec_f64(), [0.0; 5]);
    assert_eq!(bn.running_mean.get().to_vec_f64(), [0.0; 5]);
    assert_eq!(bn.running_var.get().to_vec_f64(), [1.0; 5]);
    assert_eq!((bn.momentum, bn.eps), (0.1, 1e-5));
}

#[test]
fn init_is_reproducible_from_the_seed() {
    let a = net(&mut Rng::new(7)).state_dict();
    let b = net(&mut Rng::new(7)).state_dict();
    let c = net(&mut Rng::new(8)).state_dict();
    let w = "layer1.0.a.conv.weight";
    assert_eq!(a[w].to_vec_f64(), b[w].to_vec_f64());
    assert_ne!(a[w].to_vec_f64(), c[w].to_vec_f64());
}

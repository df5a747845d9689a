//! Float64 gradgradchecks, one test per op family: the graph-building
//! rule of every op, its agreement with the tensor rule, and its own
//! derivative against central differences of the gradient.

use autograd::{gradgradcheck_named, GradcheckOptions, Var};
use tensor::{DType, PadMode, Rng, Tensor, View};

fn randn(shape: &[usize], seed: u64) -> Tensor {
    Tensor::randn(shape, 0.0, 1.0, DType::F64, &mut Rng::new(seed))
}

fn uniform(shape: &[usize], low: f64, high: f64, seed: u64) -> Tensor {
    Tensor::rand_uniform(shape, low, high, DType::F64, &mut Rng::new(seed))
}

fn assert_second(what: &str, f: impl Fn(&[Var]) -> Var, inputs: &[(&str, Tensor)]) {
    assert_second_with(what, f, inputs, &GradcheckOptions::default());
}

fn assert_second_with(
    what: &str,
    f: impl Fn(&[Var]) -> Var,
    inputs: &[(&str, Tensor)],
    opts: &GradcheckOptions,
) {
    match gradgradcheck_named(f, inputs, opts) {
        Ok(r) => assert!(r.passed() && r.order == 2, "{what}: {r}"),
        Err(e) => panic!("{what}: {e}"),
    }
}

#[test]
fn elementwise_binary_with_broadcasting() {
    let a = randn(&[2, 3], 1);
    let b = uniform(&[3], 0.5, 2.0, 2);
    let ab = [("a", a.clone()), ("b", b.clone())];
    assert_second("add", |v| v[0].add(&v[1]).square(), &ab);
    assert_second("sub", |v| v[1].sub(&v[0]).square(), &ab);
    assert_second("mul", |v| v[0].mul(&v[1]), &ab);
    assert_second("div", |v| v[0].div(&v[1]), &ab);
    let c = randn(&[2, 3], 3);
    let ac = [("a", a.clone()), ("c", c.clone())];
    assert_second("maximum", |v| v[0].maximum(&v[1]).square(), &ac);
    assert_second("minimum", |v| v[0].minimum(&v[1]).square(), &ac);
    let cond = a.binary(&c, tensor::BinaryOp::Gt);
    assert_second(
        "where",
        |v| Var::where_cond(&cond, &v[0], &v[1]).square(),
        &ac,
    );
    assert_second("operators", |v| &(&v[0] * 2.0) * &(&v[1] - 1.0), &ac);
}

/// An element-wise op inside the function checked.
type UnaryCase = fn(&Var) -> Var;

#[test]
fn elementwise_unary() {
    let x = randn(&[2, 3], 4);
    let pos = uniform(&[2, 3], 0.5, 2.0, 5);
    let cases: Vec<(&str, UnaryCase, &Tensor)> = vec![
        ("neg", |x| x.neg().square(), &x),
        ("exp", |x| x.exp(), &x),
        ("log", |x| x.log(), &pos),
        ("abs", |x| x.abs().square(), &x),
        ("sqrt", |x| x.sqrt(), &pos),
        ("square", |x| x.square(), &x),
        ("powf", |x| x.powf(3.0), &x),
        ("powf fractional", |x| x.powf(-1.5), &pos),
        ("clamp", |x| x.clamp(-0.5, 0.5).square(), &x),
        ("affine", |x| x.affine(-2.0, 0.5).square(), &x),
        ("leaky_relu", |x| x.leaky_relu(0.2).square(), &x),
        (
            "leaky_relu negative slope",
            |x| x.leaky_relu(-0.3).square(),
            &x,
        ),
    ];
    for (name, f, t) in cases {
        assert_second(name, |v| f(&v[0]), &[("x", t.clone())]);
    }
}

#[test]
fn reductions() {
    let x = randn(&[2, 3, 4], 6);
    let xs = [("x", x.clone())];
    assert_second("sum", |v| v[0].sum(&[1], false).square(), &xs);
    assert_second("sum keepdim", |v| v[0].sum(&[0, 2], true).square(), &xs);
    assert_second("mean", |v| v[0].mean(&[-1], false).square(), &xs);
    assert_second("mean_all", |v| v[0].mean_all().square(), &xs);
    assert_second("max", |v| v[0].max(&[1], false).square(), &xs);
    assert_second("min", |v| v[0].min(&[2], true).square(), &xs);
    assert_second("sum_to_shape", |v| v[0].sum_to_shape(&[3, 1]).square(), &xs);
}

#[test]
fn shape_ops() {
    let x = randn(&[2, 3, 4], 7);
    let y = randn(&[2, 2, 4], 8);
    let xs = [("x", x.clone())];
    assert_second("reshape", |v| v[0].reshape(&[6, 4]).square(), &xs);
    assert_second("permute", |v| v[0].permute(&[2, 0, 1]).square(), &xs);
    assert_second("transpose", |v| v[0].transpose(0, -1).square(), &xs);
    assert_second("narrow", |v| v[0].narrow(1, 1, 2).square(), &xs);
    assert_second(
        "index_select with repeats",
        |v| v[0].index_select(2, &[3, 0, 3, 1]).square(),
        &xs,
    );
    assert_second(
        "index_add_into",
        |v| v[0].index_add_into(1, &[2, 0, 2], 4).square(),
        &xs,
    );
    assert_second(
        "cat",
        |v| Var::cat(&[&v[0], &v[1]], 1).square(),
        &[("x", x.clone()), ("y", y.clone())],
    );
    assert_second(
        "stack",
        |v| Var::stack(&[&v[0].narrow(1, 0, 2), &v[1]], 0).square(),
        &[("x", x.clone()), ("y", y)],
    );
    for mode in [PadMode::Zeros, PadMode::Replicate] {
        assert_second(
            &format!("pad {mode:?}"),
            |v| v[0].pad(&[(0, 0), (1, 2), (2, 1)], mode).square(),
            &xs,
        );
    }
    assert_second("flip", |v| v[0].flip(&[0, 2]).square(), &xs);
    assert_second(
        "broadcast_to",
        |v| v[0].broadcast_to(&[3, 2, 3, 4]).square(),
        &xs,
    );
}

#[test]
fn matmul_with_broadcast_batches() {
    assert_second(
        "matmul",
        |v| v[0].matmul(&v[1]).square(),
        &[("a", randn(&[2, 3, 4], 9)), ("b", randn(&[4, 2], 10))],
    );
}

#[test]
fn conv2d_and_conv3d() {
    let opts = GradcheckOptions::default();
    for (stride, padding, dilation, seed) in
        [([1, 1], [0, 0], [1, 1], 11), ([2, 1], [1, 1], [1, 2], 12)]
    {
        assert_second_with(
            &format!("conv2d stride {stride:?} padding {padding:?} dilation {dilation:?}"),
            |v| {
                v[0].conv2d(&v[1], Some(&v[2]), stride, padding, dilation)
                    .square()
            },
            &[
                ("x", randn(&[1, 2, 5, 5], seed)),
                ("w", randn(&[2, 2, 2, 2], seed + 1)),
                ("b", randn(&[2], seed + 2)),
            ],
            &opts,
        );
    }
    assert_second(
        "conv3d",
        |v| {
            v[0].conv3d(&v[1], None, [1, 2, 1], [1, 0, 1], [1, 1, 1])
                .square()
        },
        &[
            ("x", randn(&[1, 2, 3, 3, 3], 13)),
            ("w", randn(&[2, 2, 2, 2, 2], 14)),
        ],
    );
}

#[test]
fn conv_transpose3d() {
    assert_second(
        "conv_transpose3d",
        |v| {
            v[0].conv_transpose3d(&v[1], Some(&v[2]), [2, 1, 2], [1, 0, 1], [1, 0, 0])
                .square()
        },
        &[
            ("x", randn(&[1, 2, 2, 2, 2], 15)),
            ("w", randn(&[2, 1, 3, 2, 3], 16)),
            ("b", randn(&[1], 17)),
        ],
    );
}

#[test]
fn batch_norm_training_and_evaluation() {
    let (x, w, b) = (
        randn(&[2, 2, 3, 2], 18).affine(1.5, 0.3),
        uniform(&[2], 0.5, 1.5, 19),
        randn(&[2], 20),
    );
    let (rm, rv) = (randn(&[2], 21), uniform(&[2], 0.5, 2.0, 22));
    let inputs = [("x", x), ("weight", w), ("bias", b)];
    for training in [true, false] {
        assert_second(
            &format!("batch_norm training={training}"),
            |v| {
                v[0].batch_norm(&v[1], &v[2], &rm, &rv, training, 0.1, 1e-5)
                    .0
                    .square()
            },
            &inputs,
        );
    }
    assert_second(
        "batch_norm 5-D",
        |v| v[0].batch_norm_training(&v[1], &v[2], 1e-5).0,
        &[
            ("x", randn(&[2, 2, 2, 2, 2], 23)),
            ("weight", uniform(&[2], 0.5, 1.5, 24)),
            ("bias", randn(&[2], 25)),
        ],
    );
}

#[test]
fn pooling() {
    let x = [("x", randn(&[1, 2, 5, 5], 26))];
    assert_second(
        "max_pool2d",
        |v| v[0].max_pool2d([3, 2], [2, 2], [1, 1]).square(),
        &x,
    );
    for ceil_mode in [false, true] {
        assert_second(
            &format!("avg_pool2d ceil_mode={ceil_mode}"),
            |v| v[0].avg_pool2d([2, 3], [2, 2], [1, 1], ceil_mode).square(),
            &x,
        );
    }
}

#[test]
fn resize() {
    for align in [false, true] {
        assert_second(
            &format!("resize_bilinear align_corners={align}"),
            |v| v[0].resize_bilinear([5, 3], align).square(),
            &[("x", randn(&[1, 2, 3, 4], 27))],
        );
        assert_second(
            &format!("resize_trilinear align_corners={align}"),
            |v| v[0].resize_trilinear([3, 2, 4], align).square(),
            &[("x", randn(&[1, 1, 2, 3, 2], 28))],
        );
    }
}

#[test]
fn warp_into_the_image_and_the_disparity() {
    // Disparities of a few pixels push some samples off both ends.
    let img = randn(&[1, 2, 3, 6], 29);
    let disp = uniform(&[1, 1, 3, 6], -2.5, 2.5, 30);
    for sign in [1.0, -1.0] {
        assert_second(
            &format!("warp sign {sign}"),
            |v| v[0].warp(&v[1], sign).square(),
            &[("image", img.clone()), ("disp", disp.clone())],
        );
    }
}

#[test]
fn cost_volume_both_views() {
    for view in [View::Left, View::Right] {
        assert_second(
            &format!("cost_volume {view:?}"),
            |v| v[0].cost_volume(&v[1], 3, view).square(),
            &[
                ("left", randn(&[1, 2, 2, 4], 31)),
                ("right", randn(&[1, 2, 2, 4], 32)),
            ],
        );
    }
}

#[test]
fn soft_argmin() {
    assert_second(
        "depth_soft_argmin",
        |v| v[0].depth_soft_argmin(8),
        &[("cost", randn(&[1, 3, 2, 3], 33))],
    );
}

#[test]
fn softmax_log_softmax_and_cross_entropy() {
    let x = [("x", randn(&[2, 3, 2], 34))];
    assert_second("softmax", |v| v[0].softmax(1), &x);
    assert_second("log_softmax", |v| v[0].log_softmax(-1), &x);
    // Labels with an ignored position (255).
    let labels = Tensor::from_vec(vec![0.0f64, 2.0, 255.0, 1.0], &[2, 2]);
    assert_second("cross_entropy", |v| v[0].cross_entropy(&labels, 255), &x);
}

#[test]
fn fast_mode_on_a_composite() {
    // A small conv + batch norm + warp chain, as the model chains them,
    // checked by projections.
    assert_second_with(
        "conv2d → batch_norm → leaky_relu → warp (fast)",
        |v| {
            let f = v[0]
                .conv2d(&v[1], None, [1, 1], [1, 1], [1, 1])
                .batch_norm_training(&v[2], &v[3], 1e-5)
                .0
                .leaky_relu(0.2);
            f.warp(&v[4], -1.0).abs().mean_all()
        },
        &[
            ("x", randn(&[2, 2, 3, 5], 35)),
            ("w", randn(&[2, 2, 3, 3], 36)),
            ("bn.weight", uniform(&[2], 0.5, 1.5, 37)),
            ("bn.bias", randn(&[2], 38)),
            ("disp", uniform(&[2, 1, 3, 5], 0.0, 2.0, 39)),
        ],
        &GradcheckOptions::fast(),
    );
}

#[test]
fn all_reduce_sum_over_one_replica() {
    let comm: std::sync::Arc<dyn autograd::Communicator> = std::sync::Arc::new(autograd::Solo);
    assert_second(
        "all_reduce_sum",
        |v| v[0].all_reduce_sum(&comm).square(),
        &[("x", randn(&[2, 3], 40))],
    );
}

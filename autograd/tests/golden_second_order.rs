//! Second-order golden values from PyTorch (float64): for conv2d, batch
//! norm (training and evaluation) and the warp, the gradients of
//! `⟨v, f(x)⟩` built with `create_graph`, and the gradient of
//! `Σ ⟨u_i, ∂⟨v, f⟩/∂x_i⟩` with respect to every input and to `v`, as
//! `scripts/golden_second_order.py` wrote them into `tests/golden/`.

use autograd::{grad, grad_vars, Var};
use serde_json::Value;
use tensor::Tensor;

fn tensor(v: &Value) -> Tensor {
    let shape: Vec<usize> = v["shape"]
        .as_array()
        .expect("shape")
        .iter()
        .map(|d| d.as_u64().expect("dim") as usize)
        .collect();
    let values: Vec<f64> = v["values"]
        .as_array()
        .expect("values")
        .iter()
        .map(|x| x.as_f64().expect("value"))
        .collect();
    Tensor::from_vec(values, &shape)
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("list")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn usizes(v: &Value) -> Vec<usize> {
    floats(v).into_iter().map(|x| x as usize).collect()
}

fn assert_close(what: &str, got: &Tensor, want: &Tensor) {
    assert_eq!(got.shape(), want.shape(), "{what}: shape");
    let (g, w) = (got.to_vec_f64(), want.to_vec_f64());
    let scale = w.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    let worst = g
        .iter()
        .zip(&w)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        worst <= 1e-10 * scale,
        "{what}: largest difference {worst:e} against PyTorch (largest value {scale:e})"
    );
}

/// Checks one golden case of `f`, whose inputs are the file's `names`, in
/// that order.
fn check(name: &str, names: &[&str], f: impl Fn(&[Var]) -> Var) {
    let path = format!("{}/tests/golden/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let doc: Value = serde_json::from_str(&text).expect("golden JSON");
    assert_eq!(
        doc["inputs"].as_object().map(|o| o.len()),
        Some(names.len()),
        "{name}: inputs"
    );
    let xs: Vec<Var> = names
        .iter()
        .map(|&n| Var::param(tensor(&doc["inputs"][n])))
        .collect();
    let v = Var::param(tensor(&doc["grad_output"]));
    let y = f(&xs);
    let refs: Vec<&Var> = xs.iter().collect();
    let gs = grad_vars(&y, &v, &refs, true).expect("a graph-building gradient");
    let mut s: Option<Var> = None;
    for (&n, g) in names.iter().zip(&gs) {
        let g = g.as_ref().expect("every input gets a gradient");
        assert_close(
            &format!("{name}: first-order {n}"),
            &g.value(),
            &tensor(&doc["first"][n]),
        );
        let term = g
            .mul(&Var::constant(tensor(&doc["directions"][n])))
            .sum_all();
        s = Some(match s {
            Some(acc) => acc.add(&term),
            None => term,
        });
    }
    let s = s.expect("some input");
    let mut all = refs.clone();
    all.push(&v);
    let second = grad(&s, &s.value().ones_like(), &all);
    for (n, h) in names.iter().copied().chain(["grad_output"]).zip(second) {
        let want = tensor(&doc["second"][n]);
        let got = h.unwrap_or_else(|| want.zeros_like());
        assert_close(&format!("{name}: second-order {n}"), &got, &want);
    }
}

fn params(name: &str) -> Value {
    let path = format!("{}/tests/golden/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&path).expect("golden file"))
        .expect("golden JSON");
    doc["params"].clone()
}

#[test]
fn conv2d_matches_pytorch_to_second_order() {
    let p = params("conv2d");
    let arr = |k: &str| -> [usize; 2] {
        let v = usizes(&p[k]);
        [v[0], v[1]]
    };
    let (stride, padding, dilation) = (arr("stride"), arr("padding"), arr("dilation"));
    check("conv2d", &["x", "w", "b"], |v| {
        v[0].conv2d(&v[1], Some(&v[2]), stride, padding, dilation)
            .square()
    });
}

#[test]
fn batch_norm_matches_pytorch_to_second_order() {
    let eps = params("batch_norm_train")["eps"].as_f64().expect("eps");
    check("batch_norm_train", &["x", "w", "b"], |v| {
        v[0].batch_norm_training(&v[1], &v[2], eps).0.square()
    });
    let p = params("batch_norm_eval");
    let rm = Tensor::from_vec(floats(&p["running_mean"]), &[3]);
    let rv = Tensor::from_vec(floats(&p["running_var"]), &[3]);
    let eps = p["eps"].as_f64().expect("eps");
    check("batch_norm_eval", &["x", "w", "b"], |v| {
        v[0].batch_norm(&v[1], &v[2], &rm, &rv, false, 0.1, eps)
            .0
            .square()
    });
}

#[test]
fn warp_matches_pytorch_to_second_order() {
    let sign = params("warp")["sign"].as_f64().expect("sign");
    check("warp", &["img", "disp"], |v| {
        v[0].warp(&v[1], sign).square()
    });
}

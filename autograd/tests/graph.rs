//! The tape itself: upstream gradients, accumulation, no_grad, detach and
//! the release of saved tensors after backward.

use autograd::{is_grad_enabled, no_grad, Var};
use tensor::{DType, Tensor};

fn vec_of(v: &Var) -> Vec<f64> {
    v.grad().expect("gradient").to_vec_f64()
}

#[test]
fn backward_with_an_upstream_tensor() {
    let x = Var::param(Tensor::from_vec(vec![1.0f64, 2.0, 3.0], &[3]));
    let y = x.mul(&x); // dy/dx = 2x
    y.backward_with(&Tensor::from_vec(vec![1.0f64, 0.5, -1.0], &[3]))
        .unwrap();
    assert_eq!(vec_of(&x), vec![2.0, 2.0, -6.0]);
}

#[test]
fn gradients_accumulate_over_uses_and_calls() {
    let x = Var::param(Tensor::from_vec(vec![2.0f64], &[1]));
    let y = x.add(&x).mul(&x); // 2x², dy/dx = 4x = 8
    y.sum_all().backward().unwrap();
    assert_eq!(vec_of(&x), vec![8.0]);
    // A second graph adds onto the stored gradient until it is zeroed.
    x.mul_scalar(3.0).sum_all().backward().unwrap();
    assert_eq!(vec_of(&x), vec![11.0]);
    x.zero_grad();
    assert!(x.grad().is_none_or(|g| g.to_vec_f64() == vec![0.0]));
}

#[test]
fn no_grad_records_nothing() {
    let x = Var::param(Tensor::ones(&[2], DType::F64));
    let y = no_grad(|| {
        assert!(!is_grad_enabled());
        x.mul(&x)
    });
    assert!(is_grad_enabled());
    assert!(!y.requires_grad());
    assert!(y.op_name().is_none());
}

#[test]
fn detach_cuts_the_graph() {
    let x = Var::param(Tensor::from_vec(vec![3.0f64], &[1]));
    let y = x.mul(&x.detach()); // d/dx treats the detached copy as constant
    y.sum_all().backward().unwrap();
    assert_eq!(vec_of(&x), vec![3.0]);
}

#[test]
#[should_panic(expected = "backward")]
fn saved_tensors_are_released_after_backward() {
    // The closure (and the tensors it saved) is consumed by the first
    // backward; walking the same graph again is a program error.
    let x = Var::param(Tensor::from_vec(vec![1.0f64, 2.0], &[2]));
    let y = x.exp().sum_all();
    y.backward().unwrap();
    y.backward().unwrap();
}

/// Whether `t` is the only handle on its buffer: `make_mut` copies a shared
/// buffer, and writes in place into an unshared one.
fn sole_owner(mut t: Tensor) -> bool {
    let before = t.as_slice::<f64>().as_ptr();
    before == t.make_mut::<f64>().as_ptr()
}

#[test]
fn the_graph_keeps_only_what_backward_needs() {
    let x = Var::param(Tensor::from_vec(vec![1.0f64, 2.0], &[2]));
    // `affine` saves nothing: once the program drops `y`, the graph of `z`
    // must not keep y's value alive (PyTorch frees it too).
    let y = x.add_scalar(1.0);
    let z = y.mul_scalar(2.0).sum_all();
    let value = y.value();
    drop(y);
    assert!(sole_owner(value), "the graph still holds an unsaved value");
    // `mul` saves both operands: that value is shared until backward runs.
    let a = x.add_scalar(1.0);
    let b = a.mul(&x).sum_all();
    let saved = a.value();
    drop(a);
    assert!(
        !sole_owner(saved.clone()),
        "mul's backward needs its operand"
    );
    b.backward().unwrap();
    assert!(sole_owner(saved), "backward has run: nothing needs it");
    z.backward().unwrap();
    // d/dx of sum(2(x + 1)) + sum((x + 1)·x) = 2 + 2x + 1.
    assert_eq!(vec_of(&x), vec![5.0, 7.0]);
}

#[test]
fn backward_of_a_value_that_needs_no_gradient_is_an_error() {
    let c = Var::constant(Tensor::from_vec(vec![1.0f64, 2.0], &[2]));
    assert_eq!(
        c.exp().sum_all().backward(),
        Err(autograd::BackwardError::NeedsNoGradient)
    );
    let x = Var::param(Tensor::from_vec(vec![1.0f64, 2.0], &[2]));
    let under_no_grad = no_grad(|| x.exp().sum_all());
    assert!(under_no_grad.backward().is_err());
    assert!(x.detach().sum_all().backward().is_err());
    assert!(x.grad().is_none());
}

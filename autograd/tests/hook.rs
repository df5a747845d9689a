//! `backward_with_hook`: each leaf is announced once, with its gradient
//! complete, as soon as backward has finished it — before backward reaches
//! the leaves further from the output.

use autograd::Var;
use tensor::{DType, Tensor};

fn param(v: &[f64]) -> Var {
    Var::param(Tensor::from_vec(v.to_vec(), &[v.len()]))
}

#[test]
fn leaves_are_announced_as_their_gradients_complete() {
    // A two-layer chain: w2 sits next to the output, w1 far from it; w2 is
    // used twice, so its gradient is a sum of two contributions.
    let x = Var::constant(Tensor::from_vec(vec![1.0, 2.0], &[2]));
    let (w1, w2, unused) = (param(&[3.0, 4.0]), param(&[5.0, 6.0]), param(&[7.0]));
    let h = x.mul(&w1).leaky_relu(0.5);
    let y = h.mul(&w2).add(&w2).sum_all();
    let mut seen = Vec::new();
    y.backward_with_hook(&Tensor::ones(&[], DType::F64), &mut |leaf| {
        let grad_of = |v: &Var| v.grad().map(|g| g.to_vec_f64());
        seen.push((leaf.id(), grad_of(leaf), grad_of(&w1)));
    })
    .unwrap();
    assert_eq!(seen.len(), 2, "w1 and w2, not the unused leaf");
    let (first, first_grad, w1_then) = &seen[0];
    assert_eq!(*first, w2.id());
    // d/dw2 Σ(h·w2 + w2) = h + 1 = [4, 9], complete when announced …
    assert_eq!(first_grad.as_deref(), Some(&[4.0, 9.0][..]));
    // … while w1's gradient is still to come.
    assert_eq!(*w1_then, None);
    let (second, second_grad, _) = &seen[1];
    assert_eq!(*second, w1.id());
    assert_eq!(second_grad.as_deref(), Some(&[5.0, 12.0][..]));
    assert!(unused.grad().is_none());
}

#[test]
fn gradients_accumulate_across_calls_as_with_backward() {
    let w = param(&[2.0]);
    for _ in 0..2 {
        w.mul(&w)
            .sum_all()
            .backward_with_hook(&Tensor::ones(&[], DType::F64), &mut |_| {})
            .unwrap();
    }
    assert_eq!(w.grad().unwrap().to_vec_f64(), [8.0]);
}

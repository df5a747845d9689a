//! The process-wide profile switch: the first thread that records an op
//! after `set_enabled(true)` profiles its ops, and only that thread. (Its
//! own test binary: the switch is process-wide.)

use autograd::{profile, Var};
use tensor::Tensor;

fn some_ops() {
    let x = Var::param(Tensor::from_vec(vec![1.0f32, -2.0, 3.0], &[3]));
    let y = x.mul(&x).sum_all();
    y.backward().unwrap();
}

#[test]
fn set_enabled_profiles_the_first_thread_that_records_an_op() {
    // Off by default: ops are not profiled.
    some_ops();
    assert!(profile::finish().is_none());

    // A withdrawn request starts nothing.
    profile::set_enabled(true);
    profile::set_enabled(false);
    some_ops();
    assert!(profile::finish().is_none());

    profile::set_enabled(true);
    let report = std::thread::spawn(|| {
        some_ops();
        profile::finish()
    })
    .join()
    .unwrap()
    .expect("the first thread to record an op is profiled");
    let names: Vec<&str> = report.rows.iter().map(|r| r.name).collect();
    assert!(names.contains(&"mul"), "{names:?}");
    // The request was taken: this thread is not profiled.
    some_ops();
    assert!(profile::finish().is_none());
}

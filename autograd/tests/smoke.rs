use autograd::{gradcheck, GradcheckOptions, Var};
use tensor::{DType, Rng, Tensor};

#[test]
fn smoke_chain_rule() {
    let mut rng = Rng::new(1);
    let a = Tensor::randn(&[3, 4], 0.0, 1.0, DType::F64, &mut rng);
    let b = Tensor::randn(&[4], 0.0, 1.0, DType::F64, &mut rng);
    let r = gradcheck(
        |v| v[0].mul(&v[1]).exp().add(&v[0]).softmax(1).sum(&[0], false),
        &[a.clone(), b.clone()],
        &GradcheckOptions::default(),
    );
    assert!(r.is_ok(), "{}", r.unwrap_err());
    let r = gradcheck(
        |v| v[0].matmul(&v[1].reshape(&[4, 1])).mean_all(),
        &[a, b],
        &GradcheckOptions::fast(),
    );
    assert!(r.is_ok(), "{}", r.unwrap_err());
    let x = Var::param(Tensor::ones(&[2], DType::F32));
    let y = x.mul(&x).sum_all();
    y.backward().unwrap();
    assert_eq!(x.grad().unwrap().to_vec::<f32>(), vec![2.0, 2.0]);
}

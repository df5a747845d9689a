//! Softmax cross-entropy with an ignored label.

use tensor::Tensor;

use super::softmax::log_softmax_from;
use crate::Var;

impl Var {
    /// Mean softmax cross-entropy over the labelled positions of
    /// `logits` (`N×C×…`) against `labels` (`N×…`, class indices stored as
    /// values; `ignore_index` positions excluded). With no labelled
    /// position the loss is 0, not NaN.
    pub fn cross_entropy(&self, labels: &Tensor, ignore_index: usize) -> Var {
        let x = self.value();
        let c = x.shape()[1];
        let mut want = x.shape().to_vec();
        want.remove(1);
        assert_eq!(
            labels.shape(),
            &want[..],
            "cross_entropy: labels of shape {:?} for logits of shape {:?}",
            labels.shape(),
            x.shape()
        );
        let logp = x.log_softmax(1);
        // One-hot of the labels (zero rows where ignored), as N×C×… .
        let lab = labels.to_dtype(x.dtype()).unsqueeze(1);
        let classes =
            Tensor::arange(0.0, c as f64, 1.0, x.dtype()).reshape(&class_shape(x.ndim(), c));
        let onehot = lab.eq_mask(&classes.to_device(x.device()));
        let valid = lab.ne_mask(&Tensor::full_on(
            &[],
            ignore_index as f64,
            x.dtype(),
            x.device(),
        ));
        // The count of labelled positions stays on the tensor's device.
        let one = Tensor::full_on(&[], 1.0, x.dtype(), x.device());
        let inv_n = valid.sum_all().maximum(&one).recip();
        let picked = logp.mul(&onehot).sum_all();
        let loss = picked.mul(&inv_n).mul_scalar(-1.0);
        let (glogp, gonehot, gvalid, ginv_n) =
            (logp.clone(), onehot.clone(), valid.clone(), inv_n.clone());
        Var::from_op_with_graph(
            "cross_entropy",
            loss,
            &[self],
            move |g| {
                // d/dx = (softmax − onehot) · valid / n
                let p = logp.exp().mul(&valid);
                let d = p.sub(&onehot).mul(&g.mul(&inv_n));
                vec![Some(d)]
            },
            move |g, n| {
                // The softmax as a function of the logits, from the saved
                // log-softmax: the op reads only its output, so the saved
                // log-softmax stands in for the logits' value.
                let logits = n.input(0, &glogp);
                let p = log_softmax_from(&logits, glogp.clone(), 1).exp();
                let p = p.mul(&Var::constant(gvalid.clone()));
                let scale = g.mul(&Var::constant(ginv_n.clone()));
                vec![Some(p.sub(&Var::constant(gonehot.clone())).mul(&scale))]
            },
        )
    }
}

fn class_shape(ndim: usize, c: usize) -> Vec<usize> {
    let mut s = vec![1; ndim];
    s[1] = c;
    s
}

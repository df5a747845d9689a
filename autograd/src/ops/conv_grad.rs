//! The gradients of a convolution as differentiable ops: the graph-building
//! rules of the convolutions record them. With the convolution itself
//! they close under differentiation: each one's gradients are the other
//! two (the adjoint of the input gradient is the convolution, and so on),
//! so convolutions have derivatives of every order.

use tensor::ConvParams;

use super::conv::conv_name;
use crate::Var;

impl Var {
    /// The gradient of a convolution with respect to its input (of shape
    /// `input_shape`), `self` being the output's gradient, by `weight`
    /// (`C_out × C_in × kernel…`): the transposed convolution. Linear in
    /// each of `self` and `weight`; gradients flow to both.
    pub fn conv_input_grad(&self, weight: &Var, input_shape: &[usize], params: &ConvParams) -> Var {
        let (g, w) = (self.value(), weight.value());
        let y = g.conv_input_grad(&w, input_shape, params);
        let (rg, rw) = (self.requires_grad(), weight.requires_grad());
        let w_shape = w.shape().to_vec();
        let saved_g = rw.then_some(g);
        let saved_w = rg.then_some(w);
        let (gsaved_g, gsaved_w) = (saved_g.clone(), saved_w.clone());
        let (p, gp, gw_shape) = (params.clone(), params.clone(), w_shape.clone());
        Var::from_op_with_graph(
            "conv_input_grad",
            y,
            &[self, weight],
            move |u| {
                vec![
                    saved_w.as_ref().map(|w| u.conv(w, None, &p)),
                    saved_g
                        .as_ref()
                        .map(|g| u.conv_weight_grad(g, &w_shape, &p)),
                ]
            },
            move |u, n| {
                vec![
                    gsaved_w
                        .as_ref()
                        .map(|w| u.conv_nd(conv_name(&gp), &n.input(1, w), None, gp.clone())),
                    gsaved_g
                        .as_ref()
                        .map(|g| u.conv_weight_grad(&n.input(0, g), &gw_shape, &gp)),
                ]
            },
        )
    }

    /// The gradient of a convolution of `self` (its input) with respect to
    /// a weight of shape `weight_shape`, given the output's gradient
    /// `grad_out`. Linear in each of `self` and `grad_out`; gradients flow
    /// to both.
    pub fn conv_weight_grad(
        &self,
        grad_out: &Var,
        weight_shape: &[usize],
        params: &ConvParams,
    ) -> Var {
        let (x, g) = (self.value(), grad_out.value());
        let y = x.conv_weight_grad(&g, weight_shape, params);
        let (rx, rg) = (self.requires_grad(), grad_out.requires_grad());
        let x_shape = x.shape().to_vec();
        let saved_x = rg.then_some(x);
        let saved_g = rx.then_some(g);
        let (gsaved_x, gsaved_g) = (saved_x.clone(), saved_g.clone());
        let (p, gp, gx_shape) = (params.clone(), params.clone(), x_shape.clone());
        Var::from_op_with_graph(
            "conv_weight_grad",
            y,
            &[self, grad_out],
            move |u| {
                // ⟨u, ∂w⟩ = ⟨conv(x, u), g⟩.
                vec![
                    saved_g.as_ref().map(|g| g.conv_input_grad(u, &x_shape, &p)),
                    saved_x.as_ref().map(|x| x.conv(u, None, &p)),
                ]
            },
            move |u, n| {
                vec![
                    gsaved_g
                        .as_ref()
                        .map(|g| n.input(1, g).conv_input_grad(u, &gx_shape, &gp)),
                    gsaved_x
                        .as_ref()
                        .map(|x| n.input(0, x).conv_nd(conv_name(&gp), u, None, gp.clone())),
                ]
            },
        )
    }
}

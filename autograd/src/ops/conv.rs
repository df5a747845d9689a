//! Convolutions and the 3-D transposed convolution. Each saves only what
//! its gradients need: the input for the weight gradient, the weight for
//! the input gradient. Their graph-building rules are the differentiable
//! gradient ops of [`super::conv_grad`].

use tensor::{ConvParams, Tensor};

use crate::Var;

/// The parents of a convolution: input, weight and the bias if any.
fn parents<'a>(x: &'a Var, w: &'a Var, b: Option<&'a Var>) -> Vec<&'a Var> {
    let mut p = vec![x, w];
    p.extend(b);
    p
}

/// The op's name for a convolution over `params.spatial()` axes.
pub(super) fn conv_name(params: &ConvParams) -> &'static str {
    match params.spatial() {
        2 => "conv2d",
        3 => "conv3d",
        d => panic!("conv: {d} spatial axes; 2 or 3 are supported"),
    }
}

/// A bias's gradient in `Var` ops: the output gradient summed over every
/// axis but the channel one.
fn bias_grad(g: &Var) -> Var {
    let dims: Vec<isize> = (0..g.shape().len() as isize).filter(|&d| d != 1).collect();
    g.sum(&dims, false)
}

impl Var {
    /// Convolution over 2 or 3 spatial axes (as given by `params`),
    /// recorded as `name`.
    pub(super) fn conv_nd(
        &self,
        name: &'static str,
        weight: &Var,
        bias: Option<&Var>,
        params: ConvParams,
    ) -> Var {
        let (x, w) = (self.value(), weight.value());
        let bv = bias.map(|b| b.value());
        let y = x.conv(&w, bv.as_ref(), &params);
        let (rx, rw, rb) = (
            self.requires_grad(),
            weight.requires_grad(),
            bias.is_some_and(|b| b.requires_grad()),
        );
        let x_shape = x.shape().to_vec();
        let w_shape = w.shape().to_vec();
        let saved_x = rw.then_some(x);
        let saved_w = rx.then_some(w);
        let has_bias = bias.is_some();
        let (gsaved_x, gsaved_w) = (saved_x.clone(), saved_w.clone());
        let (gx_shape, gw_shape, gparams) = (x_shape.clone(), w_shape.clone(), params.clone());
        Var::from_op_with_graph(
            name,
            y,
            &parents(self, weight, bias),
            move |g| {
                let mut grads = vec![
                    saved_w
                        .as_ref()
                        .map(|w| g.conv_input_grad(w, &x_shape, &params)),
                    saved_x
                        .as_ref()
                        .map(|x| x.conv_weight_grad(g, &w_shape, &params)),
                ];
                if has_bias {
                    grads.push(rb.then(|| g.conv_bias_grad()));
                }
                grads
            },
            move |g, n| {
                let mut grads = vec![
                    gsaved_w
                        .as_ref()
                        .map(|w| g.conv_input_grad(&n.input(1, w), &gx_shape, &gparams)),
                    gsaved_x
                        .as_ref()
                        .map(|x| n.input(0, x).conv_weight_grad(g, &gw_shape, &gparams)),
                ];
                if has_bias {
                    grads.push(rb.then(|| bias_grad(g)));
                }
                grads
            },
        )
    }

    /// Convolution over `D` spatial axes (2 or 3): `self` is
    /// `N × C_in × spatial…`, `weight` is `C_out × C_in × kernel…`, `bias`
    /// has `C_out` values. Recorded as `conv2d` or `conv3d`.
    pub fn conv<const D: usize>(
        &self,
        weight: &Var,
        bias: Option<&Var>,
        stride: [usize; D],
        padding: [usize; D],
        dilation: [usize; D],
    ) -> Var {
        let params = ConvParams::new(&stride, &padding, &dilation);
        self.conv_nd(conv_name(&params), weight, bias, params)
    }

    /// 2-D convolution: `self` is `N × C_in × H × W`, `weight` is
    /// `C_out × C_in × kH × kW`, `bias` has `C_out` values.
    pub fn conv2d(
        &self,
        weight: &Var,
        bias: Option<&Var>,
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
    ) -> Var {
        self.conv(weight, bias, stride, padding, dilation)
    }

    /// 3-D convolution: `self` is `N × C_in × D × H × W`, `weight` is
    /// `C_out × C_in × kD × kH × kW`.
    pub fn conv3d(
        &self,
        weight: &Var,
        bias: Option<&Var>,
        stride: [usize; 3],
        padding: [usize; 3],
        dilation: [usize; 3],
    ) -> Var {
        self.conv(weight, bias, stride, padding, dilation)
    }

    /// 3-D transposed convolution: `self` is `N × C_in × D × H × W`,
    /// `weight` is `C_in × C_out × kD × kH × kW` (PyTorch's layout).
    pub fn conv_transpose3d(
        &self,
        weight: &Var,
        bias: Option<&Var>,
        stride: [usize; 3],
        padding: [usize; 3],
        output_padding: [usize; 3],
    ) -> Var {
        let params = ConvParams::new(&stride, &padding, &[1; 3]);
        let (x, w) = (self.value(), weight.value());
        let bv: Option<Tensor> = bias.map(|b| b.value());
        let y = x.conv_transpose(&w, bv.as_ref(), &params, &output_padding);
        let (rx, rw, rb) = (
            self.requires_grad(),
            weight.requires_grad(),
            bias.is_some_and(|b| b.requires_grad()),
        );
        let w_shape = w.shape().to_vec();
        let saved_x = rw.then_some(x);
        let saved_w = rx.then_some(w);
        let has_bias = bias.is_some();
        let (gsaved_x, gsaved_w) = (saved_x.clone(), saved_w.clone());
        let (gw_shape, gparams) = (w_shape.clone(), params.clone());
        Var::from_op_with_graph(
            "conv_transpose3d",
            y,
            &parents(self, weight, bias),
            move |g| {
                // g has the shape of the adjoint convolution's input.
                let mut grads = vec![
                    saved_w.as_ref().map(|w| g.conv(w, None, &params)),
                    saved_x
                        .as_ref()
                        .map(|x| g.conv_weight_grad(x, &w_shape, &params)),
                ];
                if has_bias {
                    grads.push(rb.then(|| g.conv_bias_grad()));
                }
                grads
            },
            move |g, n| {
                let mut grads = vec![
                    gsaved_w
                        .as_ref()
                        .map(|w| g.conv_nd("conv3d", &n.input(1, w), None, gparams.clone())),
                    gsaved_x
                        .as_ref()
                        .map(|x| g.conv_weight_grad(&n.input(0, x), &gw_shape, &gparams)),
                ];
                if has_bias {
                    grads.push(rb.then(|| bias_grad(g)));
                }
                grads
            },
        )
    }
}

//! Convolution modules: `Conv<D>` over D = 2 or 3 spatial dims (`Conv2d`,
//! `Conv3d`) and ConvTranspose3d, with PyTorch's layouts (`out × in × k…`;
//! transposed: `in × out × k…`) and default initialisation (see `init`).
//! Parameters are created in f32; convert a whole tree with
//! `Module::to_dtype`.

use autograd::Var;
use tensor::{DType, Rng};

use crate::init::conv_params;
use crate::module::{join, Buffer, Forward, Module};
use crate::size::Size;

/// Report `weight` and, when present, `bias` under `prefix`.
fn visit_weight_bias(
    weight: &Var,
    bias: &Option<Var>,
    prefix: &str,
    f: &mut dyn FnMut(&str, &Var),
) {
    f(&join(prefix, "weight"), weight);
    if let Some(b) = bias {
        f(&join(prefix, "bias"), b);
    }
}

fn make_params(shape: &[usize], bias_len: usize, bias: bool, rng: &mut Rng) -> (Var, Option<Var>) {
    let (w, b) = conv_params(shape, bias.then_some(bias_len), DType::F32, rng);
    (Var::param(w), b.map(Var::param))
}

/// Convolution over `D` spatial dims (PyTorch's `nn.Conv2d` and
/// `nn.Conv3d`, one group): weight `out × in × k…`, bias `out`.
pub struct Conv<const D: usize> {
    pub weight: Var,
    pub bias: Option<Var>,
    pub stride: [usize; D],
    pub padding: [usize; D],
    pub dilation: [usize; D],
}

/// 2-D convolution (PyTorch's `nn.Conv2d`).
pub type Conv2d = Conv<2>;
/// 3-D convolution (PyTorch's `nn.Conv3d`).
pub type Conv3d = Conv<3>;

impl<const D: usize> Conv<D> {
    /// Arguments in the order of PyTorch's constructor.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        in_channels: usize,
        out_channels: usize,
        kernel: impl Size<D>,
        stride: impl Size<D>,
        padding: impl Size<D>,
        dilation: impl Size<D>,
        bias: bool,
        rng: &mut Rng,
    ) -> Conv<D> {
        let shape: Vec<usize> = [out_channels, in_channels]
            .into_iter()
            .chain(kernel.dims())
            .collect();
        let (weight, bias) = make_params(&shape, out_channels, bias, rng);
        Conv {
            weight,
            bias,
            stride: stride.dims(),
            padding: padding.dims(),
            dilation: dilation.dims(),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.conv(
            &self.weight,
            self.bias.as_ref(),
            self.stride,
            self.padding,
            self.dilation,
        )
    }
}

/// 3-D transposed convolution (PyTorch's `nn.ConvTranspose3d`, one group,
/// no dilation). Its weight is `in × out × kD × kH × kW`.
pub struct ConvTranspose3d {
    pub weight: Var,
    pub bias: Option<Var>,
    pub stride: [usize; 3],
    pub padding: [usize; 3],
    pub output_padding: [usize; 3],
}

impl ConvTranspose3d {
    /// Arguments in the order of PyTorch's constructor.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        in_channels: usize,
        out_channels: usize,
        kernel: impl Size<3>,
        stride: impl Size<3>,
        padding: impl Size<3>,
        output_padding: impl Size<3>,
        bias: bool,
        rng: &mut Rng,
    ) -> ConvTranspose3d {
        let k = kernel.dims();
        let (stride, output_padding) = (stride.dims(), output_padding.dims());
        for i in 0..3 {
            assert!(
                output_padding[i] < stride[i],
                "ConvTranspose3d: output_padding {output_padding:?} must be smaller than stride {stride:?}"
            );
        }
        let (weight, bias) = make_params(
            &[in_channels, out_channels, k[0], k[1], k[2]],
            out_channels,
            bias,
            rng,
        );
        ConvTranspose3d {
            weight,
            bias,
            stride,
            padding: padding.dims(),
            output_padding,
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.conv_transpose3d(
            &self.weight,
            self.bias.as_ref(),
            self.stride,
            self.padding,
            self.output_padding,
        )
    }
}

impl<const D: usize> Module for Conv<D> {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        visit_weight_bias(&self.weight, &self.bias, prefix, f);
    }
    fn visit_buffers(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Buffer)) {}
    fn set_training(&self, _training: bool) {}
}

impl<const D: usize> Forward for Conv<D> {
    fn forward(&self, x: &Var) -> Var {
        Conv::forward(self, x)
    }
}

impl Module for ConvTranspose3d {
    fn visit_params(&self, prefix: &str, f: &mut dyn FnMut(&str, &Var)) {
        visit_weight_bias(&self.weight, &self.bias, prefix, f);
    }
    fn visit_buffers(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Buffer)) {}
    fn set_training(&self, _training: bool) {}
}

impl Forward for ConvTranspose3d {
    fn forward(&self, x: &Var) -> Var {
        ConvTranspose3d::forward(self, x)
    }
}

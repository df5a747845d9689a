//! Forward passes of the `layers` modules the network is built from, as
//! calls of the agreed ops with each module's parameters and settings.

use autograd::Var;
use layers::{BatchNorm, Conv2d, Conv3d, ConvTranspose3d};

pub fn conv2d(c: &Conv2d, x: &Var) -> Var {
    x.conv2d(&c.weight, c.bias.as_ref(), c.stride, c.padding, c.dilation)
}

pub fn conv3d(c: &Conv3d, x: &Var) -> Var {
    x.conv3d(&c.weight, c.bias.as_ref(), c.stride, c.padding, c.dilation)
}

pub fn conv_transpose3d(c: &ConvTranspose3d, x: &Var) -> Var {
    x.conv_transpose3d(
        &c.weight,
        c.bias.as_ref(),
        c.stride,
        c.padding,
        c.output_padding,
    )
}

/// Batch-norm in the module's mode; in training the running statistics
/// are replaced by the updated ones the op returns.
pub fn batch_norm<const D: usize>(bn: &BatchNorm<D>, x: &Var) -> Var {
    let (y, running) = x.batch_norm(
        &bn.weight,
        &bn.bias,
        &bn.running_mean.get(),
        &bn.running_var.get(),
        bn.is_training(),
        bn.momentum,
        bn.eps,
    );
    if let Some((mean, var)) = running {
        bn.running_mean.set(mean);
        bn.running_var.set(var);
    }
    y
}

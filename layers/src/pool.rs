//! Pooling and resizing modules (no parameters): MaxPool2d, AvgPool2d and
//! `ResizeLinear<D>` (ResizeBilinear, ResizeTrilinear).

use autograd::Var;

use crate::module::{Buffer, Forward, Module};
use crate::size::Size;

/// 2-D max pooling (PyTorch's `nn.MaxPool2d`, floor mode, padding as −∞).
#[derive(Copy, Clone, Debug)]
pub struct MaxPool2d {
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub padding: [usize; 2],
}

impl MaxPool2d {
    pub fn new(kernel: impl Size<2>, stride: impl Size<2>, padding: impl Size<2>) -> MaxPool2d {
        MaxPool2d {
            kernel: kernel.dims(),
            stride: stride.dims(),
            padding: padding.dims(),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.max_pool2d(self.kernel, self.stride, self.padding)
    }
}

/// 2-D average pooling (PyTorch's `nn.AvgPool2d`; in ceil mode a partial
/// window at the edge averages what it holds).
#[derive(Copy, Clone, Debug)]
pub struct AvgPool2d {
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
    pub padding: [usize; 2],
    pub ceil_mode: bool,
}

impl AvgPool2d {
    pub fn new(
        kernel: impl Size<2>,
        stride: impl Size<2>,
        padding: impl Size<2>,
        ceil_mode: bool,
    ) -> AvgPool2d {
        AvgPool2d {
            kernel: kernel.dims(),
            stride: stride.dims(),
            padding: padding.dims(),
            ceil_mode,
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.avg_pool2d(self.kernel, self.stride, self.padding, self.ceil_mode)
    }
}

/// Linear resize of `N×C×spatial…` (`D` = 2 or 3 spatial dims) to
/// `N×C×size` (PyTorch's `F.interpolate(mode="bilinear")` and
/// `mode="trilinear"`).
#[derive(Copy, Clone, Debug)]
pub struct ResizeLinear<const D: usize> {
    pub size: [usize; D],
    pub align_corners: bool,
}

/// Bilinear resize of `N×C×H×W`.
pub type ResizeBilinear = ResizeLinear<2>;
/// Trilinear resize of `N×C×D×H×W`.
pub type ResizeTrilinear = ResizeLinear<3>;

impl<const D: usize> ResizeLinear<D> {
    pub fn new(size: [usize; D], align_corners: bool) -> ResizeLinear<D> {
        ResizeLinear {
            size,
            align_corners,
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.resize_linear(self.size, self.align_corners)
    }
}

impl<const D: usize> Module for ResizeLinear<D> {
    fn visit_params(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Var)) {}
    fn visit_buffers(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Buffer)) {}
    fn set_training(&self, _training: bool) {}
}

impl<const D: usize> Forward for ResizeLinear<D> {
    fn forward(&self, x: &Var) -> Var {
        ResizeLinear::forward(self, x)
    }
}

macro_rules! stateless {
    ($($ty:ty),*) => {$(
        impl Module for $ty {
            fn visit_params(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Var)) {}
            fn visit_buffers(&self, _prefix: &str, _f: &mut dyn FnMut(&str, &Buffer)) {}
            fn set_training(&self, _training: bool) {}
        }
        impl Forward for $ty {
            fn forward(&self, x: &Var) -> Var {
                <$ty>::forward(self, x)
            }
        }
    )*};
}

stateless!(MaxPool2d, AvgPool2d);

//! Pooling and resizing modules (no parameters): MaxPool2d, AvgPool2d,
//! ResizeBilinear and ResizeTrilinear.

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

/// Bilinear resize of `N×C×H×W` to `N×C×size` (PyTorch's
/// `F.interpolate(mode="bilinear")`).
#[derive(Copy, Clone, Debug)]
pub struct ResizeBilinear {
    pub size: [usize; 2],
    pub align_corners: bool,
}

impl ResizeBilinear {
    pub fn new(size: [usize; 2], align_corners: bool) -> ResizeBilinear {
        ResizeBilinear {
            size,
            align_corners,
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.resize_bilinear(self.size, self.align_corners)
    }
}

/// Trilinear resize of `N×C×D×H×W` to `N×C×size` (PyTorch's
/// `F.interpolate(mode="trilinear")`).
#[derive(Copy, Clone, Debug)]
pub struct ResizeTrilinear {
    pub size: [usize; 3],
    pub align_corners: bool,
}

impl ResizeTrilinear {
    pub fn new(size: [usize; 3], align_corners: bool) -> ResizeTrilinear {
        ResizeTrilinear {
            size,
            align_corners,
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        x.resize_trilinear(self.size, self.align_corners)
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

stateless!(MaxPool2d, AvgPool2d, ResizeBilinear, ResizeTrilinear);

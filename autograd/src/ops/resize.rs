//! Bilinear (2-D) and trilinear (3-D) resizing.

use crate::Var;

impl Var {
    /// Resize `N×C×spatial…` (`D` = 2 or 3 spatial axes) to `N×C×size` by
    /// bilinear or trilinear interpolation. Recorded as `resize_bilinear`
    /// or `resize_trilinear`.
    pub fn resize_linear<const D: usize>(&self, size: [usize; D], align_corners: bool) -> Var {
        let name = match D {
            2 => "resize_bilinear",
            3 => "resize_trilinear",
            _ => panic!("resize_linear: {D} spatial axes; 2 or 3 are supported"),
        };
        let ndim = D + 2;
        let x = self.value();
        assert!(
            x.ndim() == ndim,
            "{name}: input of shape {:?} is not {ndim}-D",
            x.shape()
        );
        let shape = x.shape().to_vec();
        let y = x.resize_linear(&size, align_corners);
        let gshape = shape.clone();
        Var::from_op_with_graph(
            name,
            y,
            &[self],
            move |g| vec![Some(g.resize_linear_backward(&shape, align_corners))],
            move |g, _| vec![Some(g.resize_linear_backward(&gshape, align_corners))],
        )
    }

    /// The gradient of [`Var::resize_linear`] for an input of shape
    /// `input_shape`, `self` being the output's gradient: a linear map
    /// whose own gradient is the resize.
    pub fn resize_linear_backward(&self, input_shape: &[usize], align_corners: bool) -> Var {
        let g = self.value();
        let size = g.shape()[2..].to_vec();
        let y = g.resize_linear_backward(input_shape, align_corners);
        let gsize = size.clone();
        Var::from_op_with_graph(
            "resize_linear_backward",
            y,
            &[self],
            move |u| vec![Some(u.resize_linear(&size, align_corners))],
            move |u, _| vec![Some(u.resize_along(&gsize, align_corners))],
        )
    }

    /// [`Var::resize_linear`] to a size given as a slice (2 or 3 axes).
    fn resize_along(&self, size: &[usize], align_corners: bool) -> Var {
        match *size {
            [h, w] => self.resize_linear([h, w], align_corners),
            [d, h, w] => self.resize_linear([d, h, w], align_corners),
            _ => panic!(
                "resize_linear: {} spatial axes; 2 or 3 are supported",
                size.len()
            ),
        }
    }

    /// Resize `N×C×H×W` to `N×C×size` by bilinear interpolation.
    pub fn resize_bilinear(&self, size: [usize; 2], align_corners: bool) -> Var {
        self.resize_linear(size, align_corners)
    }

    /// Resize `N×C×D×H×W` to `N×C×size` by trilinear interpolation.
    pub fn resize_trilinear(&self, size: [usize; 3], align_corners: bool) -> Var {
        self.resize_linear(size, align_corners)
    }
}

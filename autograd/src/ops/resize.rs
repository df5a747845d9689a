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
        Var::from_op(name, y, &[self], move |g| {
            vec![Some(g.resize_linear_backward(&shape, align_corners))]
        })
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

//! Bilinear (2-D) and trilinear (3-D) resizing.

use crate::Var;

impl Var {
    /// Resize `N×C×H×W` to `N×C×size` by bilinear interpolation.
    pub fn resize_bilinear(&self, size: [usize; 2], align_corners: bool) -> Var {
        self.resize_linear("resize_bilinear", 4, &size, align_corners)
    }

    /// Resize `N×C×D×H×W` to `N×C×size` by trilinear interpolation.
    pub fn resize_trilinear(&self, size: [usize; 3], align_corners: bool) -> Var {
        self.resize_linear("resize_trilinear", 5, &size, align_corners)
    }

    fn resize_linear(
        &self,
        name: &'static str,
        ndim: usize,
        size: &[usize],
        align_corners: bool,
    ) -> Var {
        let x = self.value();
        assert!(
            x.ndim() == ndim,
            "{name}: input of shape {:?} is not {ndim}-D",
            x.shape()
        );
        let shape = x.shape().to_vec();
        let y = x.resize_linear(size, align_corners);
        Var::from_op(name, y, &[self], move |g| {
            vec![Some(g.resize_linear_backward(&shape, align_corners))]
        })
    }
}

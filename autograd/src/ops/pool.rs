//! 2-D max and average pooling.

use crate::Var;

impl Var {
    /// Max pooling (padding acts as −∞); the gradient goes to each window's
    /// first maximum.
    pub fn max_pool2d(&self, kernel: [usize; 2], stride: [usize; 2], padding: [usize; 2]) -> Var {
        let x = self.value();
        let shape = x.shape().to_vec();
        let (y, indices) = x.max_pool2d(kernel, stride, padding);
        Var::from_op("max_pool2d", y, &[self], move |g| {
            vec![Some(g.max_pool2d_backward(
                &indices, &shape, kernel, stride, padding,
            ))]
        })
    }

    /// Average pooling; padded zeros count in the divisor, a ceil-mode
    /// overhang does not.
    pub fn avg_pool2d(
        &self,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        ceil_mode: bool,
    ) -> Var {
        let x = self.value();
        let shape = x.shape().to_vec();
        let y = x.avg_pool2d(kernel, stride, padding, ceil_mode);
        Var::from_op("avg_pool2d", y, &[self], move |g| {
            vec![Some(g.avg_pool2d_backward(
                &shape, kernel, stride, padding, ceil_mode,
            ))]
        })
    }
}

//! 2-D max and average pooling.

use std::sync::Arc;

use tensor::MaxPoolIndices;

use crate::Var;

impl Var {
    /// Max pooling (padding acts as −∞); the gradient goes to each window's
    /// first maximum.
    pub fn max_pool2d(&self, kernel: [usize; 2], stride: [usize; 2], padding: [usize; 2]) -> Var {
        let x = self.value();
        let shape = x.shape().to_vec();
        let (y, indices) = x.max_pool2d(kernel, stride, padding);
        let indices = Arc::new(indices);
        let (gindices, gshape, y_shape) = (indices.clone(), shape.clone(), y.shape().to_vec());
        Var::from_op_with_graph(
            "max_pool2d",
            y,
            &[self],
            move |g| {
                vec![Some(g.max_pool2d_backward(
                    &indices, &shape, kernel, stride, padding,
                ))]
            },
            move |g, _| {
                // The scatter to the maxima, as an index_add over the flat
                // input (its gradient gathers from them).
                let flat = flat_indices(&gindices, &gshape, &y_shape);
                let numel = gshape.iter().product();
                let n = g.value().numel();
                vec![Some(
                    g.reshape(&[n])
                        .index_add_into(0, &flat, numel)
                        .reshape(&gshape),
                )]
            },
        )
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
        let gshape = shape.clone();
        Var::from_op_with_graph(
            "avg_pool2d",
            y,
            &[self],
            move |g| {
                vec![Some(g.avg_pool2d_backward(
                    &shape, kernel, stride, padding, ceil_mode,
                ))]
            },
            move |g, _| {
                vec![Some(g.avg_pool2d_backward(
                    &gshape, kernel, stride, padding, ceil_mode,
                ))]
            },
        )
    }

    /// The gradient of [`Var::avg_pool2d`] of an input of shape
    /// `input_shape`, `self` being the output's gradient: a linear map
    /// whose own gradient is the pooling.
    pub fn avg_pool2d_backward(
        &self,
        input_shape: &[usize],
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        ceil_mode: bool,
    ) -> Var {
        let y = self
            .value()
            .avg_pool2d_backward(input_shape, kernel, stride, padding, ceil_mode);
        Var::from_op_with_graph(
            "avg_pool2d_backward",
            y,
            &[self],
            move |u| vec![Some(u.avg_pool2d(kernel, stride, padding, ceil_mode))],
            move |u, _| vec![Some(u.avg_pool2d(kernel, stride, padding, ceil_mode))],
        )
    }
}

/// Each output's maximum as an index into the whole flattened input (the
/// pooling's indices count within a plane).
fn flat_indices(indices: &MaxPoolIndices, x_shape: &[usize], y_shape: &[usize]) -> Vec<usize> {
    let in_plane = x_shape[2] * x_shape[3];
    let out_plane = (y_shape[2] * y_shape[3]).max(1);
    indices
        .to_vec()
        .iter()
        .enumerate()
        .map(|(k, &i)| (k / out_plane) * in_plane + i as usize)
        .collect()
}

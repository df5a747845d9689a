//! The convolution cases of issue 3's table, shared by the CPU benchmark
//! (`conv.rs`) and the GPU one (`cuda_conv.rs`): shapes, PyTorch's CPU
//! times, the output shape and the FLOP count of each.

#[derive(Copy, Clone, Debug)]
pub enum Kind {
    Conv2d,
    Conv3d,
    ConvTranspose3d,
}

pub struct Case {
    pub name: &'static str,
    pub kind: Kind,
    pub input: &'static [usize],
    pub weight: &'static [usize],
    pub stride: usize,
    pub padding: usize,
    pub dilation: usize,
    /// PyTorch's CPU forward and forward+backward times, in ms (the GPU
    /// benchmark does not compare with them).
    #[allow(dead_code)]
    pub torch_ms: (f64, Option<f64>),
}

pub const CASES: &[Case] = &[
    Case {
        name: "conv2d_7x7_s2_p3",
        kind: Kind::Conv2d,
        input: &[2, 3, 256, 512],
        weight: &[64, 3, 7, 7],
        stride: 2,
        padding: 3,
        dilation: 1,
        torch_ms: (23.0, Some(104.0)),
    },
    Case {
        name: "conv2d_3x3_p1",
        kind: Kind::Conv2d,
        input: &[2, 64, 64, 128],
        weight: &[64, 64, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
        torch_ms: (14.4, Some(49.8)),
    },
    Case {
        name: "conv2d_1x1",
        kind: Kind::Conv2d,
        input: &[2, 256, 64, 128],
        weight: &[64, 256, 1, 1],
        stride: 1,
        padding: 0,
        dilation: 1,
        torch_ms: (8.8, Some(38.1)),
    },
    Case {
        name: "conv2d_3x3_d2_p2",
        kind: Kind::Conv2d,
        input: &[2, 256, 32, 64],
        weight: &[256, 256, 3, 3],
        stride: 1,
        padding: 2,
        dilation: 2,
        torch_ms: (53.6, Some(180.0)),
    },
    Case {
        name: "conv3d_64to32",
        kind: Kind::Conv3d,
        input: &[1, 64, 48, 64, 128],
        weight: &[32, 64, 3, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
        torch_ms: (546.0, Some(2238.0)),
    },
    Case {
        name: "conv3d_32to32",
        kind: Kind::Conv3d,
        input: &[1, 32, 48, 64, 128],
        weight: &[32, 32, 3, 3, 3],
        stride: 1,
        padding: 1,
        dilation: 1,
        torch_ms: (285.0, Some(1109.0)),
    },
    Case {
        name: "conv_transpose3d_s2",
        kind: Kind::ConvTranspose3d,
        input: &[1, 64, 24, 32, 64],
        weight: &[64, 32, 3, 3, 3],
        stride: 2,
        padding: 1,
        dilation: 1,
        torch_ms: (148.0, None),
    },
];

impl Case {
    pub fn output_shape(&self) -> Vec<usize> {
        let (s, p, d) = (self.stride, self.padding, self.dilation);
        let mut shape = vec![self.input[0], self.weight[0]];
        for (&i, &k) in self.input[2..].iter().zip(&self.weight[2..]) {
            shape.push(match self.kind {
                Kind::Conv2d | Kind::Conv3d => (i + 2 * p - d * (k - 1) - 1) / s + 1,
                Kind::ConvTranspose3d => (i - 1) * s + d * (k - 1) + 2 - 2 * p,
            });
        }
        if let Kind::ConvTranspose3d = self.kind {
            shape[1] = self.weight[1];
        }
        shape
    }

    /// Floating-point operations of the forward pass: 2 per multiply-add.
    pub fn flops(&self, y_shape: &[usize]) -> f64 {
        let k: usize = self.weight[2..].iter().product();
        match self.kind {
            // Each output value sums C_in·k products (weight C_out × C_in × k).
            Kind::Conv2d | Kind::Conv3d => {
                2.0 * (y_shape.iter().product::<usize>() * self.weight[1] * k) as f64
            }
            // Each input value is spread over k values of each output
            // channel (weight C_in × C_out × k).
            Kind::ConvTranspose3d => {
                2.0 * (self.input.iter().product::<usize>() * self.weight[1] * k) as f64
            }
        }
    }
}

pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

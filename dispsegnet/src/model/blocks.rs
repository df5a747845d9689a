//! The building blocks of SPEC §1: conv → batch-norm (→ leaky ReLU), the
//! ResNet bottleneck, the 2-D and 3-D residual blocks and the 3-D deconv.

use autograd::Var;
use layers::{BatchNorm, BatchNorm2d, BatchNorm3d, Conv, Conv2d, Conv3d, ConvTranspose3d};
use tensor::Rng;

use super::config::LEAKY_SLOPE;
use super::fold::FoldCache;

// Values are dropped as soon as the next layer has consumed them: Rust
// keeps a statement's temporaries (and a shadowed `let`) alive to the end
// of the statement (scope), which without a graph would hold a block's
// intermediate maps beside its output.

/// `lrelu(x + y)`, with the operands and the sum freed as soon as they are
/// used (a caller's own handle on `x` keeps it, as it should).
fn residual(x: Var, y: Var) -> Var {
    let sum = x.add(&y);
    drop((x, y));
    sum.leaky_relu(LEAKY_SLOPE)
}

/// CBA (with `act`) or CB (without) over `D` spatial dims: conv, no
/// bias → batch-norm (→ leaky ReLU 0.2).
pub struct Cba<const D: usize> {
    pub conv: Conv<D>,
    pub bn: BatchNorm<D>,
    act: bool,
    folded: FoldCache,
}

/// The 2-D CBA / CB: conv k×k, stride s, dilation d, padding d·⌊k/2⌋.
pub type Cba2d = Cba<2>;
/// The 3-D CBA / CB: conv k×k×k, stride s, padding ⌊k/2⌋.
pub type Cba3d = Cba<3>;
layers::impl_module!(Cba2d { conv, bn });
layers::impl_module!(Cba3d { conv, bn });

impl<const D: usize> Cba<D> {
    pub fn forward(&self, x: &Var) -> Var {
        // Built with bias = false, so the convolution's own bias is None.
        let c = &self.conv;
        let y = self.folded.conv_then_bn(&c.weight, &self.bn, 0, |w, b| {
            x.conv(w, b, c.stride, c.padding, c.dilation)
        });
        if self.act {
            y.leaky_relu(LEAKY_SLOPE)
        } else {
            y
        }
    }
}

impl Cba2d {
    pub fn new(
        cin: usize,
        cout: usize,
        k: usize,
        s: usize,
        d: usize,
        act: bool,
        rng: &mut Rng,
    ) -> Cba2d {
        Cba {
            conv: Conv2d::new(cin, cout, k, s, d * (k / 2), d, false, rng),
            bn: BatchNorm2d::new(cout),
            act,
            folded: FoldCache::default(),
        }
    }
}

impl Cba3d {
    pub fn new(cin: usize, cout: usize, k: usize, s: usize, act: bool, rng: &mut Rng) -> Cba3d {
        Cba {
            conv: Conv3d::new(cin, cout, k, s, k / 2, 1, false, rng),
            bn: BatchNorm3d::new(cout),
            act,
            folded: FoldCache::default(),
        }
    }
}

/// ResNet-50 bottleneck: `a` 1×1 cin→mid, `b` 3×3 mid→mid (stride s,
/// dilation d), `c` 1×1 mid→4·mid without activation, shortcut `down`
/// (1×1 stride s, no activation) when the shape changes;
/// out = lrelu(c + shortcut).
pub struct Bottleneck {
    pub a: Cba2d,
    pub b: Cba2d,
    pub c: Cba2d,
    pub down: Option<Cba2d>,
}
layers::impl_module!(Bottleneck { a, b, c, down });

impl Bottleneck {
    pub fn new(cin: usize, mid: usize, s: usize, d: usize, rng: &mut Rng) -> Bottleneck {
        let cout = 4 * mid;
        Bottleneck {
            a: Cba2d::new(cin, mid, 1, 1, 1, true, rng),
            b: Cba2d::new(mid, mid, 3, s, d, true, rng),
            c: Cba2d::new(mid, cout, 1, 1, 1, false, rng),
            down: (s != 1 || cin != cout).then(|| Cba2d::new(cin, cout, 1, s, 1, false, rng)),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        let b = self.b.forward(&self.a.forward(x));
        let y = self.c.forward(&b);
        drop(b);
        match &self.down {
            Some(down) => residual(down.forward(x), y),
            None => residual(x.clone(), y),
        }
    }
}

/// 3-D residual block: out = lrelu(x + b(a(x))), `a` CBA and `b` CB 3×3×3.
pub struct Res3d {
    pub a: Cba3d,
    pub b: Cba3d,
}
layers::impl_module!(Res3d { a, b });

impl Res3d {
    pub fn new(c: usize, rng: &mut Rng) -> Res3d {
        Res3d {
            a: Cba3d::new(c, c, 3, 1, true, rng),
            b: Cba3d::new(c, c, 3, 1, false, rng),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        let y = self.b.forward(&self.a.forward(x));
        residual(x.clone(), y)
    }
}

/// 2-D residual block: out = lrelu(x + c(b(a(x)))), `a`, `b` CBA and `c`
/// CB 3×3.
pub struct Res2d {
    pub a: Cba2d,
    pub b: Cba2d,
    pub c: Cba2d,
}
layers::impl_module!(Res2d { a, b, c });

impl Res2d {
    pub fn new(c: usize, rng: &mut Rng) -> Res2d {
        Res2d {
            a: Cba2d::new(c, c, 3, 1, 1, true, rng),
            b: Cba2d::new(c, c, 3, 1, 1, true, rng),
            c: Cba2d::new(c, c, 3, 1, 1, false, rng),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        let b = self.b.forward(&self.a.forward(x));
        let y = self.c.forward(&b);
        drop(b);
        residual(x.clone(), y)
    }
}

/// Conv-transpose 3×3×3, stride 2, padding 1, output padding 1, no bias →
/// batch-norm → lrelu: doubles D, H and W.
pub struct Deconv3d {
    pub conv: ConvTranspose3d,
    pub bn: BatchNorm3d,
    folded: FoldCache,
}
layers::impl_module!(Deconv3d { conv, bn });

impl Deconv3d {
    pub fn new(cin: usize, cout: usize, rng: &mut Rng) -> Deconv3d {
        Deconv3d {
            conv: ConvTranspose3d::new(cin, cout, 3, 2, 1, 1, false, rng),
            bn: BatchNorm3d::new(cout),
            folded: FoldCache::default(),
        }
    }

    pub fn forward(&self, x: &Var) -> Var {
        // Built without bias; a transposed convolution's weight is
        // C_in × C_out × kernel, so its output channels are axis 1.
        let c = &self.conv;
        let y = self.folded.conv_then_bn(&c.weight, &self.bn, 1, |w, b| {
            x.conv_transpose3d(w, b, c.stride, c.padding, c.output_padding)
        });
        y.leaky_relu(LEAKY_SLOPE)
    }
}

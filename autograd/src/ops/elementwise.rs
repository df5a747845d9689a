//! Element-wise ops with broadcasting. Each has its tensor backward and,
//! beside it, the same rule in `Var` ops (its graph-building backward).

use tensor::{BinaryOp, Tensor, UnaryOp};

use crate::Var;

/// Gradient of a broadcast operand: sum over the broadcast dimensions.
fn unbroadcast(g: Tensor, shape: &[usize]) -> Tensor {
    g.sum_to_shape(shape)
}

/// [`unbroadcast`] in `Var` ops.
fn unbroadcast_var(g: Var, shape: &[usize]) -> Var {
    if g.shape() == shape {
        g
    } else {
        g.sum_to_shape(shape)
    }
}

/// `g · mask` for a mask that is piecewise constant in the op's inputs
/// (so a constant to their derivatives).
fn masked(g: &Var, mask: Tensor) -> Var {
    g.mul(&Var::constant(mask))
}

impl Var {
    /// Element-wise `self + o`, broadcasting as NumPy does; each operand's
    /// gradient is summed back over the dimensions it was broadcast along.
    pub fn add(&self, o: &Var) -> Var {
        let (sa, sb) = (self.shape(), o.shape());
        let (ga, gb) = (sa.clone(), sb.clone());
        Var::from_op_with_graph(
            "add",
            self.value().add(&o.value()),
            &[self, o],
            move |g| {
                vec![
                    Some(unbroadcast(g.clone(), &sa)),
                    Some(unbroadcast(g.clone(), &sb)),
                ]
            },
            move |g, _| {
                vec![
                    Some(unbroadcast_var(g.clone(), &ga)),
                    Some(unbroadcast_var(g.clone(), &gb)),
                ]
            },
        )
    }

    /// Element-wise `self − o`, broadcasting (see [`Var::add`]).
    pub fn sub(&self, o: &Var) -> Var {
        let (sa, sb) = (self.shape(), o.shape());
        let (ga, gb) = (sa.clone(), sb.clone());
        Var::from_op_with_graph(
            "sub",
            self.value().sub(&o.value()),
            &[self, o],
            move |g| {
                vec![
                    Some(unbroadcast(g.clone(), &sa)),
                    Some(unbroadcast(g.neg(), &sb)),
                ]
            },
            move |g, _| {
                vec![
                    Some(unbroadcast_var(g.clone(), &ga)),
                    Some(unbroadcast_var(g.neg(), &gb)),
                ]
            },
        )
    }

    /// Element-wise `self · o`, broadcasting (see [`Var::add`]). Saves both
    /// operands for backward.
    pub fn mul(&self, o: &Var) -> Var {
        let (a, b) = (self.value(), o.value());
        let (ra, rb) = (self.requires_grad(), o.requires_grad());
        let (sa, sb) = (a.clone(), b.clone());
        Var::from_op_with_graph(
            "mul",
            a.mul(&b),
            &[self, o],
            move |g| {
                vec![
                    ra.then(|| unbroadcast(g.mul(&b), a.shape())),
                    rb.then(|| unbroadcast(g.mul(&a), b.shape())),
                ]
            },
            move |g, n| {
                vec![
                    ra.then(|| unbroadcast_var(g.mul(&n.input(1, &sb)), sa.shape())),
                    rb.then(|| unbroadcast_var(g.mul(&n.input(0, &sa)), sb.shape())),
                ]
            },
        )
    }

    /// Element-wise `self / o`, broadcasting (see [`Var::add`]).
    pub fn div(&self, o: &Var) -> Var {
        let (a, b) = (self.value(), o.value());
        let (ra, rb) = (self.requires_grad(), o.requires_grad());
        let y = a.div(&b);
        let y_saved = y.clone();
        let (sa, sb, sy) = (a.shape().to_vec(), b.clone(), y.clone());
        Var::from_op_with_graph(
            "div",
            y,
            &[self, o],
            move |g| {
                let gb = g.div(&b);
                vec![
                    ra.then(|| unbroadcast(gb.clone(), a.shape())),
                    rb.then(|| unbroadcast(gb.mul(&y_saved).neg(), b.shape())),
                ]
            },
            move |g, n| {
                let gb = g.div(&n.input(1, &sb));
                vec![
                    ra.then(|| unbroadcast_var(gb.clone(), &sa)),
                    rb.then(|| unbroadcast_var(gb.mul(&n.output(&sy)).neg(), sb.shape())),
                ]
            },
        )
    }

    /// Element-wise maximum; where equal, the gradient is split evenly (as PyTorch).
    pub fn maximum(&self, o: &Var) -> Var {
        self.select_extreme(o, BinaryOp::Gt, "maximum")
    }

    /// Element-wise minimum; where equal, the gradient is split evenly.
    pub fn minimum(&self, o: &Var) -> Var {
        self.select_extreme(o, BinaryOp::Lt, "minimum")
    }

    fn select_extreme(&self, o: &Var, wins: BinaryOp, name: &'static str) -> Var {
        let (a, b) = (self.value(), o.value());
        let y = a.binary(
            &b,
            if name == "maximum" {
                BinaryOp::Maximum
            } else {
                BinaryOp::Minimum
            },
        );
        let (sa, sb) = (a.clone(), b.clone());
        Var::from_op_with_graph(
            name,
            y,
            &[self, o],
            move |g| {
                let (wa, wb) = winner_weights(&a, &b, wins);
                vec![
                    Some(unbroadcast(g.mul(&wa), a.shape())),
                    Some(unbroadcast(g.mul(&wb), b.shape())),
                ]
            },
            move |g, _| {
                let (wa, wb) = winner_weights(&sa, &sb, wins);
                vec![
                    Some(unbroadcast_var(masked(g, wa), sa.shape())),
                    Some(unbroadcast_var(masked(g, wb), sb.shape())),
                ]
            },
        )
    }

    /// `cond != 0 ? a : b` (cond is a constant mask).
    pub fn where_cond(cond: &Tensor, a: &Var, b: &Var) -> Var {
        let (sa, sb) = (a.shape(), b.shape());
        let c = cond.clone();
        let y = Tensor::where_cond(cond, &a.value(), &b.value());
        let (gc, ga, gb) = (c.clone(), sa.clone(), sb.clone());
        Var::from_op_with_graph(
            "where",
            y,
            &[a, b],
            move |g| {
                let zero = g.zeros_like();
                vec![
                    Some(unbroadcast(Tensor::where_cond(&c, g, &zero), &sa)),
                    Some(unbroadcast(Tensor::where_cond(&c, &zero, g), &sb)),
                ]
            },
            move |g, _| {
                let zero = Var::constant(g.value().zeros_like());
                vec![
                    Some(unbroadcast_var(Var::where_cond(&gc, g, &zero), &ga)),
                    Some(unbroadcast_var(Var::where_cond(&gc, &zero, g), &gb)),
                ]
            },
        )
    }

    /// An element-wise op whose backward needs its input: `vjp(g, x)` on
    /// tensors, `graph(g, x)` in `Var` ops.
    fn unary_op_x(
        &self,
        name: &'static str,
        op: UnaryOp,
        vjp: impl FnOnce(&Tensor, &Tensor) -> Tensor + Send + Sync + 'static,
        graph: impl Fn(&Var, &Var) -> Var + Send + Sync + 'static,
    ) -> Var {
        let x = self.value();
        let xs = x.clone();
        Var::from_op_with_graph(
            name,
            x.unary(op),
            &[self],
            move |g| vec![Some(vjp(g, &x))],
            move |g, n| vec![Some(graph(g, &n.input(0, &xs)))],
        )
    }

    /// An element-wise op whose backward needs its output: `vjp(g, y)`.
    /// Saving the output, not the input, lets the input go once its own
    /// users are done with it.
    fn unary_op_y(
        &self,
        name: &'static str,
        op: UnaryOp,
        vjp: impl FnOnce(&Tensor, &Tensor) -> Tensor + Send + Sync + 'static,
        graph: impl Fn(&Var, &Var) -> Var + Send + Sync + 'static,
    ) -> Var {
        let y = self.value().unary(op);
        let (ys, yg) = (y.clone(), y.clone());
        Var::from_op_with_graph(
            name,
            y,
            &[self],
            move |g| vec![Some(vjp(g, &ys))],
            move |g, n| vec![Some(graph(g, &n.output(&yg)))],
        )
    }

    /// `−x`.
    pub fn neg(&self) -> Var {
        Var::from_op_with_graph(
            "neg",
            self.value().neg(),
            &[self],
            |g| vec![Some(g.neg())],
            |g, _| vec![Some(g.neg())],
        )
    }

    /// `eˣ`; its backward is `g · eˣ`, from the saved output.
    pub fn exp(&self) -> Var {
        self.unary_op_y("exp", UnaryOp::Exp, |g, y| g.mul(y), |g, y| g.mul(y))
    }

    /// Natural logarithm (NaN below 0, −∞ at 0, as the forward gives).
    pub fn log(&self) -> Var {
        self.unary_op_x("log", UnaryOp::Log, |g, x| g.div(x), |g, x| g.div(x))
    }

    /// |x|; the gradient at 0 is 0 (as PyTorch).
    pub fn abs(&self) -> Var {
        self.unary_op_x(
            "abs",
            UnaryOp::Abs,
            |g, x| g.mul_unary(x, UnaryOp::Sign),
            |g, x| masked(g, x.value().unary(UnaryOp::Sign)),
        )
    }

    /// `√x`; the gradient `g / (2√x)` is infinite at 0.
    pub fn sqrt(&self) -> Var {
        self.unary_op_y(
            "sqrt",
            UnaryOp::Sqrt,
            |g, y| g.div(y).mul_scalar(0.5),
            |g, y| g.div(y).mul_scalar(0.5),
        )
    }

    /// `x²`.
    pub fn square(&self) -> Var {
        self.unary_op_x(
            "square",
            UnaryOp::Square,
            |g, x| g.mul(x).mul_scalar(2.0),
            |g, x| g.mul(x).mul_scalar(2.0),
        )
    }

    /// `xᵖ` for a constant exponent `p`; gradient `p·xᵖ⁻¹·g`.
    pub fn powf(&self, p: f64) -> Var {
        self.unary_op_x(
            "powf",
            UnaryOp::Powf(p),
            move |g, x| g.mul(&x.powf(p - 1.0)).mul_scalar(p),
            move |g, x| g.mul(&x.powf(p - 1.0)).mul_scalar(p),
        )
    }

    /// Clamp into `[lo, hi]`; the gradient passes where `lo <= x <= hi`.
    pub fn clamp(&self, lo: f64, hi: f64) -> Var {
        self.unary_op_x(
            "clamp",
            UnaryOp::Clamp(lo, hi),
            move |g, x| g.mul_unary(x, UnaryOp::InRange(lo, hi)),
            move |g, x| masked(g, x.value().unary(UnaryOp::InRange(lo, hi))),
        )
    }

    /// `x * scale + shift`.
    pub fn affine(&self, scale: f64, shift: f64) -> Var {
        Var::from_op_with_graph(
            "affine",
            self.value().affine(scale, shift),
            &[self],
            move |g| vec![Some(g.mul_scalar(scale))],
            move |g, _| vec![Some(g.mul_scalar(scale))],
        )
    }

    /// `x + v` for a constant `v`.
    pub fn add_scalar(&self, v: f64) -> Var {
        self.affine(1.0, v)
    }

    /// `x · v` for a constant `v`.
    pub fn mul_scalar(&self, v: f64) -> Var {
        self.affine(v, 0.0)
    }

    /// `x` where positive, `slope·x` elsewhere. For `slope >= 0` the
    /// output's sign is the input's, so backward keeps the output (which
    /// the next op usually keeps too) and the input is freed early, as
    /// PyTorch's in-place activation allows.
    pub fn leaky_relu(&self, slope: f64) -> Var {
        let op = UnaryOp::LeakyReluGrad(slope);
        let grad = move |g: &Tensor, v: &Tensor| g.mul_unary(v, op);
        let graph = move |g: &Var, v: &Var| masked(g, v.value().unary(op));
        if slope >= 0.0 {
            self.unary_op_y("leaky_relu", UnaryOp::LeakyRelu(slope), grad, graph)
        } else {
            self.unary_op_x("leaky_relu", UnaryOp::LeakyRelu(slope), grad, graph)
        }
    }
}

/// The share of the gradient each operand of `maximum`/`minimum` gets:
/// all to the winner (`wins` says where `a` wins), half each on ties.
fn winner_weights(a: &Tensor, b: &Tensor, wins: BinaryOp) -> (Tensor, Tensor) {
    let a_wins = a.binary(b, wins);
    let tie = a.binary(b, BinaryOp::Eq).mul_scalar(0.5);
    let wa = a_wins.add(&tie);
    let wb = wa.affine(-1.0, 1.0);
    (wa, wb)
}

macro_rules! impl_operator {
    ($tr:ident, $m:ident, $f:ident) => {
        impl std::ops::$tr<&Var> for &Var {
            type Output = Var;
            fn $m(self, o: &Var) -> Var {
                self.$f(o)
            }
        }
        impl std::ops::$tr<f64> for &Var {
            type Output = Var;
            fn $m(self, o: f64) -> Var {
                let v = self.value();
                let c = Var::constant(tensor::Tensor::full_on(&[], o, v.dtype(), v.device()));
                self.$f(&c)
            }
        }
    };
}

impl_operator!(Add, add, add);
impl_operator!(Sub, sub, sub);
impl_operator!(Mul, mul, mul);
impl_operator!(Div, div, div);

impl std::ops::Neg for &Var {
    type Output = Var;
    fn neg(self) -> Var {
        Var::neg(self)
    }
}

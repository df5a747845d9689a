//! Finite differences along the last two dims of `N×C×H×W` maps.

use autograd::Var;

/// Which image axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Along a row (width, dim 3).
    X,
    /// Along a column (height, dim 2).
    Y,
}

impl Axis {
    fn dim(self) -> isize {
        match self {
            Axis::X => 3,
            Axis::Y => 2,
        }
    }
}

/// Forward difference f(i+1) − f(i): one fewer element along the axis.
pub fn diff1(f: &Var, axis: Axis) -> Var {
    let d = axis.dim();
    let n = f.value().dim(d);
    f.narrow(d, 1, n - 1).sub(&f.narrow(d, 0, n - 1))
}

/// Second difference f(i+1) − 2f(i) + f(i−1) on interior positions: two
/// fewer elements along the axis.
pub fn diff2(f: &Var, axis: Axis) -> Var {
    let d = axis.dim();
    let n = f.value().dim(d);
    f.narrow(d, 2, n - 2)
        .sub(&f.narrow(d, 1, n - 2).mul_scalar(2.0))
        .add(&f.narrow(d, 0, n - 2))
}

/// The interior positions of `f` along the axis (those `diff2` is at).
pub fn interior(f: &Var, axis: Axis) -> Var {
    let d = axis.dim();
    let n = f.value().dim(d);
    f.narrow(d, 1, n - 2)
}

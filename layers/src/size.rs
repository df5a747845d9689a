//! Kernel, stride, padding and dilation given as one number for every
//! spatial dim or as one per dim, as PyTorch accepts `3` or `(3, 3)`.

/// A size for `N` spatial dims.
pub trait Size<const N: usize> {
    fn dims(self) -> [usize; N];
}

impl<const N: usize> Size<N> for usize {
    fn dims(self) -> [usize; N] {
        [self; N]
    }
}

impl<const N: usize> Size<N> for [usize; N] {
    fn dims(self) -> [usize; N] {
        self
    }
}

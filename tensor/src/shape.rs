//! Shape arithmetic shared by the kernels.

/// Row-major strides of a contiguous tensor of this shape.
pub fn strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

/// A dimension index that may be negative (counting from the end).
pub fn normalize_dim(dim: isize, ndim: usize, op: &str) -> usize {
    let d = if dim < 0 { dim + ndim as isize } else { dim };
    assert!(
        d >= 0 && (d as usize) < ndim,
        "{op}: dimension {dim} out of range for a tensor of {ndim} dimensions"
    );
    d as usize
}

/// NumPy broadcasting of two shapes.
pub fn broadcast_shapes(a: &[usize], b: &[usize], op: &str) -> Vec<usize> {
    let n = a.len().max(b.len());
    (0..n)
        .map(|i| {
            let da = if i + a.len() >= n {
                a[i + a.len() - n]
            } else {
                1
            };
            let db = if i + b.len() >= n {
                b[i + b.len() - n]
            } else {
                1
            };
            if da == db || db == 1 {
                da
            } else if da == 1 {
                db
            } else {
                panic!("{op}: shapes {a:?} and {b:?} do not broadcast")
            }
        })
        .collect()
}

/// Strides to read a tensor of shape `src` as if it had the (broadcast)
/// shape `dst`: 0 along broadcast dimensions.
pub fn broadcast_strides(src: &[usize], dst: &[usize]) -> Vec<usize> {
    let s = strides(src);
    let off = dst.len() - src.len();
    (0..dst.len())
        .map(|i| {
            if i < off || src[i - off] == 1 {
                0
            } else {
                s[i - off]
            }
        })
        .collect()
}

/// Split a shape around a contiguous block of dimensions `[lo, hi)` into
/// (outer, block, inner) element counts.
pub fn split3(shape: &[usize], lo: usize, hi: usize) -> (usize, usize, usize) {
    (
        shape[..lo].iter().product(),
        shape[lo..hi].iter().product(),
        shape[hi..].iter().product(),
    )
}

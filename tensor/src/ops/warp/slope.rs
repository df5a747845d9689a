//! The slope of the warp along the disparity, and its adjoint: what the
//! warp's second derivatives need (autograd's graph-building rule of
//! `warp_backward_disp`). Host kernels only: on CUDA these panic, naming
//! the op, until they have a GPU twin.

use super::cpu::{sample, scatter_to_neighbours};
use super::layout;
use crate::cpu::par::build_chunks;
use crate::dtype::Element;
use crate::ops::dispatch::{operands, Operands};
use crate::tensor::Tensor;

impl Tensor {
    /// `∂ warp(self, disp) / ∂ disp` per channel (`N×C×H×W`, the image
    /// `self`'s shape): `sign·(img[x0 + 1] − img[x0])` where the sample
    /// lies strictly inside the row, zero where it is clamped. Linear in
    /// the image; `warp_backward_disp` is its product with the output
    /// gradient, summed over channels.
    pub fn warp_slope(&self, disp: &Tensor, sign: f64) -> Tensor {
        let (_, c, h, w) = layout("warp_slope", self, disp);
        match operands("warp_slope", [self, disp]) {
            Operands::Cpu([img, d]) => crate::dispatch_dtype!(img.dtype(), T => Tensor::from_vec(
                slope(img.as_slice::<T>(), d.as_slice::<T>(), (c, h, w), sign),
                img.shape(),
            )),
            #[cfg(feature = "cuda")]
            Operands::Cuda(_) => panic!(
                "warp_slope: no CUDA kernel yet (second derivatives of warp run on the CPU only)"
            ),
        }
    }

    /// The adjoint of [`Tensor::warp_slope`] in the image, given `self` of
    /// the image's shape: each value, times `sign`, added to its sample's
    /// right neighbour and taken from its left one (nothing where clamped).
    pub fn warp_slope_backward(&self, disp: &Tensor, sign: f64) -> Tensor {
        let (_, c, h, w) = layout("warp_slope_backward", self, disp);
        match operands("warp_slope_backward", [self, disp]) {
            Operands::Cpu([u, d]) => crate::dispatch_dtype!(u.dtype(), T => Tensor::from_vec(
                slope_backward(u.as_slice::<T>(), d.as_slice::<T>(), (c, h, w), sign),
                u.shape(),
            )),
            #[cfg(feature = "cuda")]
            Operands::Cuda(_) => panic!(
                "warp_slope_backward: no CUDA kernel yet (second derivatives of warp run on the CPU only)"
            ),
        }
    }
}

fn slope<T: Element>(img: &[T], d: &[T], (c, h, w): (usize, usize, usize), sign: f64) -> Vec<T> {
    let (s, last) = (T::from_f64_lossy(sign), T::from_f64_lossy((w - 1) as f64));
    build_chunks(img.len(), w, 2 * img.len(), |r, row: &mut [T]| {
        let (n, y) = (r / (c * h), r % h);
        let src = &img[r * w..(r + 1) * w];
        let dr = &d[(n * h + y) * w..(n * h + y + 1) * w];
        for (x, (o, &dv)) in row.iter_mut().zip(dr).enumerate() {
            let (x0, _, inside) = sample(x, dv, s, last, w);
            if inside {
                *o = s * (src[x0 + 1] - src[x0]);
            }
        }
    })
}

fn slope_backward<T: Element>(u: &[T], d: &[T], dims: (usize, usize, usize), sign: f64) -> Vec<T> {
    let s = T::from_f64_lossy(sign);
    scatter_to_neighbours(u, d, dims, sign, |_, inside| {
        if inside {
            (-s, s)
        } else {
            (T::zero(), T::zero())
        }
    })
}

#[cfg(test)]
mod tests {
    use crate::{DType, Rng, Tensor};

    /// Both kernels against their definitions: the slope is what
    /// `warp_backward_disp` sums over channels, and the adjoint satisfies
    /// ⟨u, slope(img)⟩ = ⟨slope_backward(u), img⟩.
    #[test]
    fn slope_and_its_adjoint() {
        let mut rng = Rng::new(3);
        let img = Tensor::randn(&[2, 3, 4, 7], 0.0, 1.0, DType::F64, &mut rng);
        // Disparities that push some samples off both ends of the row.
        let d = Tensor::randn(&[2, 1, 4, 7], 0.0, 4.0, DType::F64, &mut rng);
        let g = Tensor::randn(&[2, 3, 4, 7], 0.0, 1.0, DType::F64, &mut rng);
        let s = img.warp_slope(&d, -1.0);
        let via_disp = img.warp_backward_disp(&d, &g, -1.0).to_vec_f64();
        let summed = g.mul(&s).sum(&[1], true).to_vec_f64();
        for (a, b) in via_disp.iter().zip(&summed) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        let u = Tensor::randn(&[2, 3, 4, 7], 0.0, 1.0, DType::F64, &mut rng);
        let lhs = u.mul(&s).sum_all().to_vec_f64()[0];
        let rhs = u
            .warp_slope_backward(&d, -1.0)
            .mul(&img)
            .sum_all()
            .to_vec_f64()[0];
        assert!((lhs - rhs).abs() < 1e-12, "{lhs} vs {rhs}");
        assert!(s.to_vec_f64().contains(&0.0), "no clamped sample");
    }
}

//! Band-limited fractal gradient noise for textures.
//!
//! Textures are functions of the world point, so a surface point has the
//! same colour in both views. The octaves follow natural images' spectrum
//! (power ∝ 1/f^2.5, see [`GAIN`]): structure at every scale, so a
//! photometric loss has a slope towards the true disparity from afar, not
//! only at it. Octaves whose lattice is finer than about 2–4 pixels along the
//! row are faded out, so that the image is band-limited along the rows
//! (where stereo matching interpolates) and the right view warped by the true
//! disparity reproduces the left.

use super::geom::V3;

#[inline]
fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

#[inline]
fn grad(h: u32, x: f64, y: f64, z: f64) -> f64 {
    match h & 15 {
        0 | 12 => x + y,
        1 | 13 => -x + y,
        2 => x - y,
        3 => -x - y,
        4 => x + z,
        5 => -x + z,
        6 => x - z,
        7 => -x - z,
        8 => y + z,
        9 | 14 => -y + z,
        10 => y - z,
        _ => -y - z,
    }
}

#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Perlin gradient noise in 3-D, roughly in [−1, 1], lattice spacing 1.
pub fn perlin3(p: V3, seed: u32) -> f64 {
    let (fx, fy, fz) = (p.x.floor(), p.y.floor(), p.z.floor());
    let (xi, yi, zi) = (fx as i32, fy as i32, fz as i32);
    let (x, y, z) = (p.x - fx, p.y - fy, p.z - fz);
    let (u, v, w) = (fade(x), fade(y), fade(z));
    let g = |dx: i32, dy: i32, dz: i32| {
        grad(
            hash3(xi + dx, yi + dy, zi + dz, seed),
            x - dx as f64,
            y - dy as f64,
            z - dz as f64,
        )
    };
    let x00 = lerp(g(0, 0, 0), g(1, 0, 0), u);
    let x10 = lerp(g(0, 1, 0), g(1, 1, 0), u);
    let x01 = lerp(g(0, 0, 1), g(1, 0, 1), u);
    let x11 = lerp(g(0, 1, 1), g(1, 1, 1), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

#[inline]
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Pixel footprint of a surface point in world units: along the image row
/// (`x`) and column (`y`).
#[derive(Debug, Clone, Copy)]
pub struct Footprint {
    pub x: f64,
    pub y: f64,
}

impl Footprint {
    /// Weight of an octave of lattice spacing `lambda`: zero once the lattice
    /// is finer than 2 pixels along the row (where matching interpolates) or
    /// 1 pixel along the column; one from 4 and 2 pixels on.
    #[inline]
    pub fn weight(&self, lambda: f64) -> f64 {
        smoothstep(2.0 * self.x, 4.0 * self.x, lambda) * smoothstep(self.y, 2.0 * self.y, lambda)
    }

    /// Width over which a hard pattern edge is smoothed.
    #[inline]
    pub fn aa(&self) -> f64 {
        self.x.max(0.5 * self.y).max(1e-4)
    }
}

/// Amplitude ratio of successive octaves. Natural images have a power
/// spectrum ∝ 1/f^α with α ≈ 2 (Field 1987; van der Schaaf and van Hateren
/// 1996: 1.9 ± 0.4), i.e. about equal variance in every octave; a ratio g
/// gives α = 2 − 2·log2(g), here 2.5. (Halving the amplitude per octave, the
/// usual fBm, gives α = 4: images too smooth at the pixel scale.)
pub const GAIN: f64 = 0.85;

/// Fractal noise with a natural-image spectrum: octaves of lattice spacing
/// `lambda_max / 2^k`, k < `max_octaves`, with amplitude `GAIN^k`, faded by
/// the footprint. Normalised over all `max_octaves` octaves (not only those
/// the footprint keeps), so the colour of a point does not depend on its
/// distance; roughly in [−1, 1].
pub fn fbm(p: V3, seed: u32, lambda_max: f64, fp: Footprint, max_octaves: usize) -> f64 {
    let mut sum = 0.0;
    let mut lambda = lambda_max;
    let mut amp = 1.0;
    for k in 0..max_octaves as u32 {
        let w = fp.weight(lambda);
        if w <= 0.0 {
            // The weight falls with the spacing: every finer octave is faded too.
            break;
        }
        let q = p * (1.0 / lambda) + V3::new(17.3 * k as f64, 5.1 * k as f64, -11.7 * k as f64);
        sum += amp * w * perlin3(q, seed.wrapping_add(k.wrapping_mul(0x9e37_79b9)));
        lambda *= 0.5;
        amp *= GAIN;
    }
    let g2 = GAIN * GAIN;
    let norm = ((1.0 - g2.powi(max_octaves as i32)) / (1.0 - g2)).sqrt();
    // 1.04: the spread of the first version (amplitudes halving, sum × 0.9),
    // which the materials' contrasts were tuned with.
    sum * 1.04 / norm
}

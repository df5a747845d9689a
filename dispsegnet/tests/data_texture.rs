//! The generated images look like natural images to a photometric loss:
//! their power spectrum falls off as 1/f² (amplitude 1/f) over every band,
//! not flat like white noise, and the photometric error of a warp grows
//! steadily with the distance from the true disparity instead of jumping to
//! a plateau one pixel away.

use dispsegnet::data::synth::noise::{fbm, Footprint};
use dispsegnet::data::synth::{generate, geom::V3, SynthConfig, SynthPair};

/// In-place iterative radix-2 FFT of (re, im); the length is a power of two.
fn fft(re: &mut [f64], im: &mut [f64]) {
    let n = re.len();
    assert!(n.is_power_of_two() && im.len() == n);
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let ang = -2.0 * std::f64::consts::PI / len as f64;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (s, c) = (ang * k as f64).sin_cos();
                let (a, b) = (start + k, start + k + len / 2);
                let tr = re[b] * c - im[b] * s;
                let ti = re[b] * s + im[b] * c;
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
            }
        }
        len <<= 1;
    }
}

/// Radially averaged power spectrum of an `h × w` image (both powers of
/// two), Hann-windowed, mean removed: mean power in octave bands of radial
/// frequency [2^k, 2^(k+1)) cycles per `h` pixels, k = 1 .. log2(h/2).
fn octave_power(img: &[f64], h: usize, w: usize) -> Vec<f64> {
    let mean = img.iter().sum::<f64>() / img.len() as f64;
    let hann =
        |i: usize, n: usize| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos();
    let mut re: Vec<f64> = (0..h * w)
        .map(|k| (img[k] - mean) * hann(k / w, h) * hann(k % w, w))
        .collect();
    let mut im = vec![0.0; h * w];
    for y in 0..h {
        fft(&mut re[y * w..(y + 1) * w], &mut im[y * w..(y + 1) * w]);
    }
    let (mut cr, mut ci) = (vec![0.0; h], vec![0.0; h]);
    for x in 0..w {
        for y in 0..h {
            cr[y] = re[y * w + x];
            ci[y] = im[y * w + x];
        }
        fft(&mut cr, &mut ci);
        for y in 0..h {
            re[y * w + x] = cr[y];
            im[y * w + x] = ci[y];
        }
    }
    let bands = (h / 2).trailing_zeros() as usize - 1;
    let (mut sum, mut cnt) = (vec![0.0; bands], vec![0usize; bands]);
    for y in 0..h {
        for x in 0..w {
            // Frequency in cycles per h pixels on both axes.
            let fy = if y <= h / 2 {
                y as f64
            } else {
                y as f64 - h as f64
            };
            let fx = if x <= w / 2 {
                x as f64
            } else {
                x as f64 - w as f64
            } * h as f64
                / w as f64;
            let f = (fx * fx + fy * fy).sqrt();
            if f < 2.0 || f >= (h / 2) as f64 {
                continue;
            }
            let k = f.log2().floor() as usize - 1;
            sum[k] += re[y * w + x].powi(2) + im[y * w + x].powi(2);
            cnt[k] += 1;
        }
    }
    sum.iter().zip(&cnt).map(|(s, &c)| s / c as f64).collect()
}

/// Slopes of log2(power) from one octave band to the next (−2 for 1/f²).
fn slopes(p: &[f64]) -> Vec<f64> {
    p.windows(2).map(|w| (w[1] / w[0]).log2()).collect()
}

fn grey(p: &SynthPair, right: bool) -> Vec<f64> {
    let img = if right { &p.right } else { &p.left };
    img.chunks_exact(3)
        .map(|c| (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0)
        .collect()
}

#[test]
fn spectrum_estimate_is_flat_for_white_noise() {
    // The estimator itself: white noise has the same power in every band.
    // The lowest band holds few frequencies, so one image's first slope
    // lies anywhere in about ±1.5 depending on the seed (3 seeds in 30 had
    // every slope within 0.2); the power averaged over 128 images keeps
    // them within about ±0.15.
    let mut rng = tensor::Rng::new(5);
    let n = 256;
    let mut power = Vec::new();
    for _ in 0..128 {
        let img: Vec<f64> = (0..n * n).map(|_| rng.next_f64()).collect();
        let p = octave_power(&img, n, n);
        power.resize(p.len(), 0.0);
        power.iter_mut().zip(&p).for_each(|(sum, v)| *sum += v);
    }
    let s = slopes(&power);
    eprintln!("white noise: power slopes {s:.2?}");
    assert!(s.iter().all(|v| v.abs() < 0.2), "{s:.2?}");
}

#[test]
fn texture_has_a_natural_spectrum() {
    // The texture alone, sampled on a flat surface at one unit per pixel.
    // The renderer passes the pixel footprint, so octaves finer than 2–4
    // pixels fade out: the top band (wavelengths 2–4 px) rolls off by design,
    // the others follow 1/f^α with α near natural images' 2 (2.5 by design).
    let n = 256;
    let fp = Footprint { x: 1.0, y: 1.0 };
    let img: Vec<f64> = (0..n * n)
        .map(|k| {
            fbm(
                V3::new((k % n) as f64, (k / n) as f64, 0.5),
                7,
                128.0,
                fp,
                12,
            )
        })
        .collect();
    let s = slopes(&octave_power(&img, n, n));
    eprintln!("texture: octave-to-octave power slopes {s:.2?}");
    for (k, &v) in s.iter().enumerate().take(s.len() - 1) {
        assert!(
            (-3.5..=-1.5).contains(&v),
            "band {k}: slope {v:.2}: {s:.2?}"
        );
    }
}

#[test]
fn generated_images_have_natural_spectra() {
    let cfg = SynthConfig::default();
    for i in 0..3 {
        let p = generate(&cfg, 21, i);
        for right in [false, true] {
            let s = slopes(&octave_power(&grey(&p, right), cfg.height, cfg.width));
            let mean = s.iter().sum::<f64>() / s.len() as f64;
            let view = if right { "right" } else { "left" };
            eprintln!("pair {i} {view}: power slopes {s:.2?}, mean {mean:.2}");
            // About −2 per octave (white noise: 0; an image without fine
            // detail falls much faster at the top). The lowest band
            // (wavelengths of 64–128 px) is left out: one large smooth
            // region, sky or a wall, makes it steeper in some scenes.
            for (k, &v) in s.iter().enumerate().skip(1) {
                assert!(
                    (-3.5..=-1.5).contains(&v),
                    "band {k}: slope {v:.2}: {s:.2?}"
                );
            }
            assert!((-3.2..=-2.0).contains(&mean), "mean slope {mean:.2}");
        }
    }
}

/// Mean absolute photometric error (grey levels) between the left image and
/// the right image warped by the ground truth plus `delta`, on pixels with
/// ground truth whose shifted source lies inside the image.
fn photometric_error(p: &SynthPair, delta: f64) -> f64 {
    let (h, w) = (p.height, p.width);
    let (l, r) = (grey(p, false), grey(p, true));
    let (mut sum, mut n) = (0.0, 0usize);
    for y in 0..h {
        for x in 0..w {
            let d = p.disp_occ[y * w + x] as f64;
            if d <= 0.0 {
                continue;
            }
            let xr = x as f64 - d - delta;
            if xr < 0.0 || xr > (w - 1) as f64 {
                continue;
            }
            let x0 = (xr.floor() as usize).min(w - 2);
            let a = xr - x0 as f64;
            let v = r[y * w + x0] * (1.0 - a) + r[y * w + x0 + 1] * a;
            sum += (v - l[y * w + x]).abs();
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn photometric_error_slopes_towards_the_true_disparity_from_afar() {
    let cfg = SynthConfig::default();
    let shifts = [0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 24.0];
    for i in 0..3 {
        let p = generate(&cfg, 33, i);
        for sign in [1.0, -1.0] {
            let e: Vec<f64> = shifts
                .iter()
                .map(|&s| photometric_error(&p, sign * s))
                .collect();
            eprintln!("pair {i} shift sign {sign}: error {e:.2?} at {shifts:?} px");
            for k in 1..e.len() {
                assert!(
                    e[k] > e[k - 1],
                    "pair {i}: error {e:.2?} does not grow with the shift"
                );
            }
            // Still growing far out (texture of fine noise alone would be
            // flat from a pixel or two on).
            assert!(
                e[6] > 1.5 * e[3],
                "pair {i}: error {e:.2?} flat from 4 px on"
            );
        }
    }
}

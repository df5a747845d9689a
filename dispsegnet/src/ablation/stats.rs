//! The statistics of the ablation: Student-t intervals of a mean over
//! seeds, and the standard error of a D1 from per-pair pixel counts.

/// ln Γ(x) for x > 0 (Lanczos, g = 7, nine terms: about 15 digits).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Γ(x)Γ(1 − x) = π / sin(πx).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + G + 0.5;
    let sum = C[1..]
        .iter()
        .enumerate()
        .fold(C[0], |s, (i, c)| s + c / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

/// The continued fraction of the incomplete beta function (modified
/// Lentz), converging for x < (a + 1) / (a + b + 2).
fn beta_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let mut c = 1.0;
    let mut d = 1.0 - (a + b) * x / (a + 1.0);
    d = 1.0 / if d.abs() < TINY { TINY } else { d };
    let mut h = d;
    for m in 1..=300 {
        let m = m as f64;
        let m2 = 2.0 * m;
        for num in [
            m * (b - m) * x / ((a + m2 - 1.0) * (a + m2)),
            -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1.0)),
        ] {
            d = 1.0 + num * d;
            d = 1.0 / if d.abs() < TINY { TINY } else { d };
            c = 1.0 + num / c;
            if c.abs() < TINY {
                c = TINY;
            }
            h *= d * c;
        }
        if (d * c - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The regularised incomplete beta function I_x(a, b), 0 ≤ x ≤ 1.
fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(a, b, x) / a
    } else {
        1.0 - front * beta_fraction(b, a, 1.0 - x) / b
    }
}

/// P(T ≤ t) for Student's t with `df` degrees of freedom.
pub fn student_t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * incomplete_beta(0.5 * df, 0.5, df / (df + t * t));
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// The `p` quantile of Student's t with `df` degrees of freedom (the t
/// with P(T ≤ t) = p), found by bisection on the distribution function.
pub fn student_t_quantile(p: f64, df: f64) -> f64 {
    assert!(
        p > 0.0 && p < 1.0 && df > 0.0,
        "student_t_quantile: p = {p} must lie in (0, 1) and df = {df} be positive"
    );
    if p < 0.5 {
        return -student_t_quantile(1.0 - p, df);
    }
    let mut hi = 1.0;
    while student_t_cdf(hi, df) < p {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, df) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-13 * hi.max(1.0) {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// A mean over `n` values with the half-width of its two-sided 95 %
/// Student-t interval (None for a single value, which has no spread).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanInterval {
    pub n: usize,
    pub mean: f64,
    pub sd: Option<f64>,
    pub half_width: Option<f64>,
}

impl MeanInterval {
    /// The mean of `values` and its 95 % interval; None for no values.
    pub fn of(values: &[f64]) -> Option<MeanInterval> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = (n > 1).then(|| {
            let ss: f64 = values.iter().map(|v| (v - mean).powi(2)).sum();
            (ss / (n - 1) as f64).sqrt()
        });
        let half_width =
            sd.map(|sd| student_t_quantile(0.975, (n - 1) as f64) * sd / (n as f64).sqrt());
        Some(MeanInterval {
            n,
            mean,
            sd,
            half_width,
        })
    }
}

/// The outliers and the pixels with ground truth of one validation pair.
pub type Counts = (u64, u64);

/// The standard error of a D1, Σ outliers / Σ pixels over the pairs,
/// from its pairs' counts: the ratio estimator's, treating the pairs (not
/// the pixels, which are not independent within an image) as the sample,
/// SE² = Σ (o_i − R·n_i)² / (k (k − 1) n̄²). None for fewer than two
/// pairs or no pixels.
pub fn d1_standard_error(pairs: &[Counts]) -> Option<f64> {
    difference_standard_error(&[], pairs)
}

/// The standard error of D1(b) − D1(a), both measured on the same pairs
/// in the same order (so their per-pair errors partly cancel); `a` empty:
/// the standard error of D1(b) alone. None where the pairs differ in
/// number, there are fewer than two, or a side has no pixels.
pub fn difference_standard_error(a: &[Counts], b: &[Counts]) -> Option<f64> {
    let k = b.len();
    if k < 2 || !(a.is_empty() || a.len() == k) {
        return None;
    }
    // Each side's linearised per-pair contribution (o_i − R·n_i) / n̄.
    let contributions = |side: &[Counts]| -> Option<Vec<f64>> {
        let (o, n) = side
            .iter()
            .fold((0u64, 0u64), |(o, n), p| (o + p.0, n + p.1));
        if n == 0 {
            return None;
        }
        let (r, mean_n) = (o as f64 / n as f64, n as f64 / side.len() as f64);
        Some(
            side.iter()
                .map(|&(o, n)| (o as f64 - r * n as f64) / mean_n)
                .collect(),
        )
    };
    let zb = contributions(b)?;
    let z: Vec<f64> = if a.is_empty() {
        zb
    } else {
        let za = contributions(a)?;
        zb.iter().zip(&za).map(|(b, a)| b - a).collect()
    };
    let ss: f64 = z.iter().map(|v| v * v).sum();
    Some((ss / (k * (k - 1)) as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn t_quantiles_match_the_closed_forms_and_the_tables() {
        // df = 1 (Cauchy): tan(π(p − ½)); df = 2: (2p − 1)·√(2 / (4p(1 − p))).
        let p: f64 = 0.975;
        let cauchy = (std::f64::consts::PI * (p - 0.5)).tan();
        let two = (2.0 * p - 1.0) * (2.0 / (4.0 * p * (1.0 - p))).sqrt();
        assert!(close(student_t_quantile(p, 1.0), cauchy, 1e-9));
        assert!(close(student_t_quantile(p, 2.0), two, 1e-9));
        // Tabulated 97.5 % points, and the normal's 1.959964 in the limit.
        for (df, t) in [
            (4.0, 2.776_445_105),
            (9.0, 2.262_157_163),
            (30.0, 2.042_272_456),
        ] {
            let got = student_t_quantile(p, df);
            assert!(close(got, t, 1e-8), "df {df}: {got}");
        }
        assert!(close(student_t_quantile(p, 1e7), 1.959_963_985, 1e-6));
        // Symmetry, and the CDF inverts the quantile.
        assert!(close(student_t_quantile(0.025, 4.0), -2.776_445_105, 1e-8));
        assert!(close(
            student_t_cdf(student_t_quantile(0.9, 3.0), 3.0),
            0.9,
            1e-10
        ));
    }

    #[test]
    fn a_mean_over_seeds_has_a_t_interval_and_one_value_has_none() {
        // −1, −0.5, +0.5: mean −1/3, sd √(7/12), t(0.975, 2) = 4.302653.
        let m = MeanInterval::of(&[-1.0, -0.5, 0.5]).unwrap();
        assert_eq!(m.n, 3);
        assert!(close(m.mean, -1.0 / 3.0, 1e-12));
        assert!(close(m.sd.unwrap(), (7.0f64 / 12.0).sqrt(), 1e-12));
        let half = 4.302_652_730 * (7.0f64 / 12.0).sqrt() / 3f64.sqrt();
        assert!(close(m.half_width.unwrap(), half, 1e-8), "{m:?}");
        let one = MeanInterval::of(&[2.5]).unwrap();
        assert_eq!(
            (one.n, one.mean, one.sd, one.half_width),
            (1, 2.5, None, None)
        );
        assert_eq!(MeanInterval::of(&[]), None);
    }

    #[test]
    fn the_standard_error_of_a_d1_comes_from_its_pairs() {
        // Equal pixel counts: the SE of the mean of the pairs' rates
        // 0.1, 0.3, 0.2, i.e. 0.1 / √3.
        let pairs = [(1, 10), (3, 10), (2, 10)];
        let se = d1_standard_error(&pairs).unwrap();
        assert!(close(se, 0.1 / 3f64.sqrt(), 1e-12), "{se}");
        assert_eq!(d1_standard_error(&pairs[..1]), None);
        assert_eq!(d1_standard_error(&[(0, 0), (0, 0)]), None);
        // A second run wrong on the same pixels and one more on each pair:
        // the per-pair errors cancel, the difference is known exactly.
        let b = [(2, 10), (4, 10), (3, 10)];
        assert!(difference_standard_error(&pairs, &b).unwrap() < 1e-12);
        // Unrelated errors add: rates 0.3, 0.1, 0.2 against 0.1, 0.3, 0.2.
        let c = [(3, 10), (1, 10), (2, 10)];
        let se_diff = difference_standard_error(&pairs, &c).unwrap();
        assert!(close(se_diff, 2.0 * se, 1e-12), "{se_diff}");
        assert_eq!(difference_standard_error(&pairs, &c[..2]), None);
    }
}

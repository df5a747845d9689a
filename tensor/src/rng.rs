//! A small seeded generator (xoshiro256**), so every random tensor, weight
//! initialisation, generated data set and crop is reproducible from a seed
//! on every platform.

/// xoshiro256** seeded through SplitMix64. [`Rng::new`] gives one stream
/// per seed; [`Rng::derive`] gives independent streams of one seed (a
/// generated pair per index, a crop per step).
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
    spare_normal: Option<f64>,
}

/// The SplitMix64 finaliser: a bijection of u64 that mixes every bit into
/// every other.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

impl Rng {
    pub fn new(seed: u64) -> Rng {
        // SplitMix64 expands the seed into the four state words.
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(GOLDEN_GAMMA);
            mix64(z)
        };
        Rng {
            s: [next(), next(), next(), next()],
            spare_normal: None,
        }
    }

    /// The generator of stream `stream` of `seed`: streams of one seed, and
    /// the same stream of different seeds, are independent of each other
    /// and of `Rng::new(seed)` (the seed and the stream are hashed into the
    /// new generator's seed). The same (seed, stream) always gives the
    /// same generator, so item `i` of a sequence can be drawn without
    /// drawing those before it.
    pub fn derive(seed: u64, stream: u64) -> Rng {
        Rng::new(mix64(
            seed.wrapping_add(mix64(stream.wrapping_add(GOLDEN_GAMMA))),
        ))
    }

    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi) (`lo + (hi − lo) · u`, u from
    /// [`next_f64`](Rng::next_f64)).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// True with probability `p` (never for p ≤ 0, always for p ≥ 1); one
    /// draw either way.
    pub fn chance(&mut self, p: f64) -> bool {
        self.next_f64() < p
    }

    /// Uniform integer in [0, n). Panics when n = 0.
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "Rng::below: empty range");
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Shuffles `v` in place, every order equally likely (Fisher–Yates,
    /// `v.len() − 1` draws).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }

    /// Standard normal (Box–Muller, caching the second value).
    pub fn next_normal(&mut self) -> f64 {
        if let Some(v) = self.spare_normal.take() {
            return v;
        }
        let u1 = 1.0 - self.next_f64(); // (0, 1]
        let u2 = self.next_f64();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare_normal = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Values of the generator as it was before derive, range, chance and
    // shuffle were added to it.
    const PIN_U64: [u64; 3] = [
        11091344671253066420,
        13793997310169335082,
        1900383378846508768,
    ];
    const PIN_F64: u64 = 0x3fb5_780b_2e0c_2ec0;
    const PIN_BELOW: usize = 378;
    const PIN_NORMAL: (u64, u64) = (0x3ff5_8040_c37f_1762, 0xbfe6_03e4_8643_db8f);

    #[test]
    fn streams_are_pinned() {
        // Weight initialisation, random tensors and the golden and gradcheck
        // tests depend on these streams; they must not change.
        let mut r = Rng::new(0);
        let u: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        assert_eq!(u, PIN_U64);
        let mut r = Rng::new(42);
        assert_eq!(r.next_f64().to_bits(), PIN_F64);
        assert_eq!(r.below(1000), PIN_BELOW);
        assert_eq!(r.next_normal().to_bits(), PIN_NORMAL.0);
        assert_eq!(r.next_normal().to_bits(), PIN_NORMAL.1);
    }

    #[test]
    fn derive_gives_reproducible_independent_streams() {
        let first = |mut r: Rng| -> Vec<u64> { (0..4).map(|_| r.next_u64()).collect() };
        assert_eq!(first(Rng::derive(7, 3)), first(Rng::derive(7, 3)));
        let streams = [
            first(Rng::new(7)),
            first(Rng::derive(7, 0)),
            first(Rng::derive(7, 1)),
            first(Rng::derive(7, 1 << 40)),
            first(Rng::derive(8, 0)),
            first(Rng::derive(8, 1)),
            first(Rng::derive(0, 0)),
        ];
        for (i, a) in streams.iter().enumerate() {
            for b in &streams[i + 1..] {
                assert_ne!(a, b);
            }
        }
        // Neighbouring streams are uncorrelated: their first draws agree in
        // about half their bits.
        let mut same = 0u32;
        for k in 0..1000u64 {
            let a = Rng::derive(1, k).next_u64();
            let b = Rng::derive(1, k + 1).next_u64();
            same += (!(a ^ b)).count_ones();
        }
        let frac = same as f64 / 64000.0;
        assert!((frac - 0.5).abs() < 0.01, "{frac}");
    }

    #[test]
    fn range_and_chance() {
        let mut r = Rng::new(1);
        let xs: Vec<f64> = (0..10_000).map(|_| r.range(-2.0, 3.0)).collect();
        assert!(xs.iter().all(|x| (-2.0..3.0).contains(x)));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.05, "{mean}");
        // range is next_f64 scaled: the same draw.
        let (mut a, mut b) = (Rng::new(9), Rng::new(9));
        assert_eq!(a.range(1.5, 4.0), 1.5 + 2.5 * b.next_f64());
        let hits = (0..10_000).filter(|_| r.chance(0.3)).count();
        assert!((2800..3200).contains(&hits), "{hits}");
        assert!((0..1000).all(|_| !r.chance(0.0) && r.chance(1.0)));
    }

    #[test]
    fn below_is_uniform() {
        let mut r = Rng::new(1);
        let mut counts = [0usize; 5];
        for _ in 0..5000 {
            counts[r.below(5)] += 1;
        }
        assert!(counts.iter().all(|&c| c > 900 && c < 1100), "{counts:?}");
        assert!((0..100).all(|_| r.below(1) == 0));
    }

    #[test]
    #[should_panic(expected = "empty range")]
    fn below_zero_panics() {
        Rng::new(0).below(0);
    }

    #[test]
    fn shuffle_permutes_uniformly() {
        let mut r = Rng::new(3);
        let mut v: Vec<usize> = (0..50).collect();
        r.shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_ne!(v, sorted);
        let mut w: Vec<usize> = (0..50).collect();
        Rng::new(3).shuffle(&mut w);
        assert_eq!(v, w);
        // Each of the 6 orders of 3 items about equally often.
        let mut counts = std::collections::HashMap::new();
        for _ in 0..6000 {
            let mut v = [0, 1, 2];
            r.shuffle(&mut v);
            *counts.entry(v).or_insert(0) += 1;
        }
        assert_eq!(counts.len(), 6);
        assert!(counts.values().all(|&c| c > 850 && c < 1150), "{counts:?}");
        r.shuffle::<u8>(&mut []);
        r.shuffle(&mut [1]);
    }
}

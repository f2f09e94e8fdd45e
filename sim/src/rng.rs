//! Deterministic random numbers: a seeded generator for sequential draws
//! (scene generation, VIO drift) and a stateless hash for per-pixel and
//! per-point noise, so a frame's noise does not depend on the order in
//! which pixels are computed.
//!
//! The generator is xoshiro256** seeded through SplitMix64 (both public
//! algorithms by Blackman and Vigna); the hash is the SplitMix64 finaliser.

/// One SplitMix64 step: advances `state` and returns a well-mixed word.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    mix64(*state)
}

/// The SplitMix64 finaliser: a bijective 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a seed and up to three integer coordinates.
pub fn hash3(seed: u64, a: u64, b: u64, c: u64) -> u64 {
    let h = mix64(seed ^ 0x51_7CC1_B727_220A);
    let h = mix64(h ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let h = mix64(h ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    mix64(h ^ c.wrapping_mul(0x1656_67B1_9E37_79F9))
}

/// A uniform number in `[0, 1)` from 53 bits of `word`.
pub fn unit_f64(word: u64) -> f64 {
    (word >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal sample from two hash words (Box–Muller).
pub fn gaussian_from(word_a: u64, word_b: u64) -> f64 {
    // 1 - u keeps the logarithm's argument in (0, 1].
    let u1 = 1.0 - unit_f64(word_a);
    let u2 = unit_f64(word_b);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A standard normal sample for the coordinates `(a, b, c)` under `seed`.
pub fn hash_gaussian(seed: u64, a: u64, b: u64, c: u64) -> f64 {
    let h = hash3(seed, a, b, c);
    gaussian_from(h, mix64(h ^ 0xA5A5_A5A5_A5A5_A5A5))
}

/// An approximately standard normal sample for `(a, b, c)` under `seed`,
/// cheaper than [`hash_gaussian`]: the Irwin–Hall sum of four 16-bit
/// uniforms from one hash, centred and scaled to unit variance (bounded at
/// ±3.46 σ). Used for per-pixel and per-beam sensor noise.
pub fn hash_gaussian_fast(seed: u64, a: u64, b: u64, c: u64) -> f64 {
    let h = hash3(seed, a, b, c);
    let sum = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    // Four uniforms on [0, 1): mean 2, variance 4/12.
    (sum as f64 / 65_536.0 - 2.0) * 3f64.sqrt()
}

/// xoshiro256**: a small, fast, seedable generator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator for `seed` (every seed, 0 included, gives a usable state).
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        Rng {
            s: [
                splitmix64(&mut sm),
                splitmix64(&mut sm),
                splitmix64(&mut sm),
                splitmix64(&mut sm),
            ],
        }
    }

    /// A generator derived from this seed and a stream number, so that
    /// independent consumers of one seed do not share draws.
    pub fn stream(seed: u64, stream: u64) -> Self {
        Rng::new(hash3(seed, stream, 0x5354_5245_414D, 0))
    }

    /// The next 64 random bits.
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

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        unit_f64(self.next_u64())
    }

    /// Uniform in `[lo, hi)` (returns `lo` when `hi <= lo`).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            lo
        } else {
            lo + (hi - lo) * self.unit()
        }
    }

    /// Uniform integer in `0..n` (0 when `n == 0`).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            // Lemire's multiply-shift; the tiny bias is irrelevant here.
            ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
        }
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A standard normal sample.
    pub fn gaussian(&mut self) -> f64 {
        let a = self.next_u64();
        let b = self.next_u64();
        gaussian_from(a, b)
    }

    /// One element of a non-empty slice, or `None` for an empty one.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> Option<&'a T> {
        items.get(self.below(items.len()))
    }

    /// One element drawn with probability proportional to its `weight`
    /// (non-negative), or `None` for an empty slice. One draw of the stream
    /// either way.
    pub fn pick_weighted<'a, T>(
        &mut self,
        items: &'a [T],
        weight: impl Fn(&T) -> f64,
    ) -> Option<&'a T> {
        let total: f64 = items.iter().map(&weight).sum();
        let mut left = self.unit() * total;
        items
            .iter()
            .find(|item| {
                left -= weight(item);
                left < 0.0
            })
            .or(items.last())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_weighted_pick_follows_the_weights() {
        let mut rng = Rng::new(9);
        let items = [0.0, 1.0, 3.0];
        let mut counts = [0usize; 3];
        for _ in 0..4000 {
            let got = rng.pick_weighted(&items, |w| *w).unwrap();
            counts[items.iter().position(|w| w == got).unwrap()] += 1;
        }
        assert_eq!(counts[0], 0, "a zero weight is never drawn");
        // Expected 1000 and 3000; binomial σ ≈ 27.
        assert!((850..1150).contains(&counts[1]), "{counts:?}");
        assert!(rng.pick_weighted(&[] as &[f64], |w| *w).is_none());
    }

    #[test]
    fn same_seed_same_sequence() {
        let mut a = Rng::new(42);
        let mut b = Rng::new(42);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        assert_ne!(Rng::new(1).next_u64(), Rng::new(2).next_u64());
        assert_ne!(Rng::stream(1, 0).next_u64(), Rng::stream(1, 1).next_u64());
    }

    #[test]
    fn uniform_and_gaussian_moments() {
        let mut rng = Rng::new(7);
        let n = 20_000;
        let (mut sum, mut sum2, mut usum) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let g = rng.gaussian();
            sum += g;
            sum2 += g * g;
            let u = rng.unit();
            assert!((0.0..1.0).contains(&u));
            usum += u;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
        assert!((usum / n as f64 - 0.5).abs() < 0.01);
        for _ in 0..1000 {
            assert!(rng.below(7) < 7);
        }
        assert_eq!(rng.below(0), 0);
    }

    #[test]
    fn fast_gaussian_has_unit_variance() {
        let n = 50_000u64;
        let (mut sum, mut sum2) = (0.0, 0.0);
        for i in 0..n {
            let g = hash_gaussian_fast(1, i, 2, 3);
            sum += g;
            sum2 += g * g;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.03,
            "{mean} {var}"
        );
    }

    #[test]
    fn hash_noise_is_a_pure_function() {
        assert_eq!(hash_gaussian(3, 1, 2, 3), hash_gaussian(3, 1, 2, 3));
        assert_ne!(hash3(3, 1, 2, 3), hash3(3, 1, 2, 4));
        assert!(hash_gaussian(3, 1, 2, 3).is_finite());
    }
}

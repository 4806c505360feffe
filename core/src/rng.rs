//! The portable random stream that the host sampler and the onboard sampler share, so that a
//! sample drawn on a workstation and one drawn on the flight computer from the same seed are
//! the same numbers, bit for bit.
//!
//! It uses only integer arithmetic, IEEE 754 binary64 `+ - * /` and the correctly rounded
//! square root, never a fused multiply-add or the platform's `ln`, so every conforming
//! implementation reproduces it.
//!
//! **Generator.** SplitMix64 (Steele, Lea and Flood 2014; [`SplitMix64`]): state
//! `s += 0x9E3779B97F4A7C15`, output `z = s; z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9;
//! z = (z ^ (z >> 27)) * 0x94D049BB133111EB; z ^ (z >> 31)` (wrapping u64 arithmetic).
//!
//! **One stream per sample.** Sample `j` (0-based over the whole run) has its own generator
//! whose initial state is [`stream_state`]`(seed, j)`: the first output of a SplitMix64
//! started at `seed ^ (j * 0xD1B54A32D192ED03)` (wrapping). Both steps are bijections, so
//! distinct `j` give distinct streams, and a sample's numbers do not depend on the batch it
//! was drawn in.
//!
//! **Uniform** (f32 in `[0, 1)`): `((u >> 40) as f32) * 2^-24` for the next output `u`
//! (exact: 24 bits).
//!
//! **Gaussian** (f32): Marsaglia's polar method in binary64, by pairs. Draw
//! `a = 2 U1 - 1`, `b = 2 U2 - 1` with `Uk = ((u >> 11) as f64) * 2^-53` from two
//! consecutive outputs; `s = a*a + b*b` (two products, then the sum); if `s >= 1` or
//! `s == 0`, reject both and draw again; else `f = sqrt(-2 * ln(s) / s)` and the pair is
//! `((a * f) as f32, (b * f) as f32)` (round to nearest), `a`'s first. `ln` is [`ln_f64`].
//! A request for an odd number of values drops the second value of its last pair; nothing
//! is carried over between requests.
//!
//! The sampler asks for `6 n` uniforms for the start image, then `6 n` Gaussians per Langevin
//! step (the zero padding row included, as the host does for the whole `[1, 6, n]` image).

/// A SplitMix64 generator (Steele, Lea and Flood 2014), also the dataset's shuffle.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator whose state is `seed`.
    pub const fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..bound`, by Lemire's multiply-shift with rejection; 0 for `bound == 0`.
    pub fn below(&mut self, bound: u64) -> u64 {
        if bound == 0 {
            return 0;
        }
        loop {
            let m = u128::from(self.next_u64()) * u128::from(bound);
            let low = m as u64;
            if low >= bound.wrapping_neg() % bound {
                return (m >> 64) as u64;
            }
        }
    }
}

/// `ln 2` in binary64 (0x3FE62E42FEFA39EF).
const LN_2: f64 = core::f64::consts::LN_2;

/// Natural logarithm of a positive, finite, normal `x`, by a fixed sequence of IEEE 754
/// operations so that any implementation reproduces its bits:
///
/// 1. `e = ((bits >> 52) & 0x7FF) - 1023`; `m = from_bits((bits & 0x000F_FFFF_FFFF_FFFF) |
///    0x3FF0_0000_0000_0000)` in \[1, 2); if `m > SQRT_2` (0x3FF6A09E667F3BCD) then
///    `m = m * 0.5; e = e + 1`, so m is in (0.707, 1.415\].
/// 2. `t = (m - 1) / (m + 1)`, `z = t * t`; `p = 1/23`, then for k = 10 down to 0:
///    `p = p * z + 1/(2k + 1)` (each `1/(2k+1)` the binary64 constant `1.0 / (2k+1) as f64`).
/// 3. `ln x = (e as f64) * LN_2 + 2 * t * p`, evaluated as `(e * LN_2) + ((2 * t) * p)`.
///
/// |t| <= 0.1716, so the truncated atanh series is accurate to about 1e-16 relative. Values
/// outside the domain are not checked (the polar method only passes `s` in [2^-104, 1)).
pub fn ln_f64(x: f64) -> f64 {
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7FF) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000F_FFFF_FFFF_FFFF) | 0x3FF0_0000_0000_0000);
    if m > core::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let t = (m - 1.0) / (m + 1.0);
    let z = t * t;
    let mut p = 1.0 / 23.0;
    for k in (0..=10).rev() {
        p = p * z + 1.0 / (2 * k + 1) as f64;
    }
    (e as f64) * LN_2 + (2.0 * t) * p
}

/// The initial SplitMix64 state of sample `sample`'s stream for `seed`: the first output of a
/// SplitMix64 started at `seed ^ sample * 0xD1B54A32D192ED03` (wrapping multiply).
pub fn stream_state(seed: u64, sample: u64) -> u64 {
    SplitMix64::new(seed ^ sample.wrapping_mul(0xD1B5_4A32_D192_ED03)).next_u64()
}

/// One sample's portable stream: uniforms and polar-method Gaussians (module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NoiseStream {
    rng: SplitMix64,
}

impl NoiseStream {
    /// The stream of sample `sample` (index over the whole run) for `seed`.
    pub fn new(seed: u64, sample: u64) -> Self {
        NoiseStream {
            rng: SplitMix64::new(stream_state(seed, sample)),
        }
    }

    /// The next U[0, 1) value: the top 24 bits of one output, times 2^-24.
    pub fn uniform(&mut self) -> f32 {
        ((self.rng.next_u64() >> 40) as f32) * (1.0 / 16_777_216.0)
    }

    /// The next pair of N(0, 1) values (polar method).
    pub fn gaussian_pair(&mut self) -> (f32, f32) {
        const TWO_M53: f64 = 1.0 / 9_007_199_254_740_992.0;
        loop {
            let a = 2.0 * ((self.rng.next_u64() >> 11) as f64 * TWO_M53) - 1.0;
            let b = 2.0 * ((self.rng.next_u64() >> 11) as f64 * TWO_M53) - 1.0;
            let s = a * a + b * b;
            if s >= 1.0 || s == 0.0 {
                continue;
            }
            // libm's sqrt is correctly rounded, as IEEE 754 requires of every sqrt.
            let f = libm::sqrt(-2.0 * ln_f64(s) / s);
            return ((a * f) as f32, (b * f) as f32);
        }
    }

    /// Fills `out` with N(0, 1) values, pair by pair (an odd length drops the last pair's
    /// second value).
    pub fn fill_gaussian(&mut self, out: &mut [f32]) {
        let mut chunks = out.chunks_exact_mut(2);
        for pair in &mut chunks {
            let (a, b) = self.gaussian_pair();
            pair[0] = a;
            pair[1] = b;
        }
        if let [last] = chunks.into_remainder() {
            *last = self.gaussian_pair().0;
        }
    }

    /// Fills `out` with U[0, 1) values.
    pub fn fill_uniform(&mut self, out: &mut [f32]) {
        for v in out {
            *v = self.uniform();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_matches_std_closely() {
        let mut x = 2f64.powi(-104);
        while x < 1.0 {
            let (a, b) = (ln_f64(x), x.ln());
            assert!((a - b).abs() <= 4e-16 * b.abs().max(1.0), "{x}: {a} vs {b}");
            x *= 1.013;
        }
        assert_eq!(ln_f64(1.0), 0.0);
    }

    #[test]
    fn splitmix_first_output_of_zero() {
        // The published first output of SplitMix64 seeded with 0.
        assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(stream_state(0, 0), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn streams_are_distinct_per_sample() {
        let draw = |j| {
            let mut s = NoiseStream::new(7, j);
            let mut v = [0f32; 8];
            s.fill_uniform(&mut v);
            v
        };
        assert_ne!(draw(0), draw(1));
    }

    #[test]
    fn gaussians_have_unit_moments() {
        let mut s = NoiseStream::new(3, 0);
        let mut v = [0f32; 20_000];
        s.fill_gaussian(&mut v);
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = v.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / n;
        // Standard errors: 0.007 for the mean, 0.01 for the variance.
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }

    #[test]
    fn below_stays_in_range() {
        let mut r = SplitMix64::new(1);
        assert!((0..1000).all(|_| r.below(7) < 7));
        assert_eq!(r.below(0), 0);
    }
}

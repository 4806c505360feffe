//! Noise sources for the sampler: the start image `x0 ~ U[0, 1)` and the Langevin noise
//! `z ~ N(0, 1)`, injected through [`NoiseSource`] so that a test (or another sampler, such
//! as traj-core's) can feed the identical stream.
//!
//! Two implementations:
//!
//! - [`TchNoise`]: libtorch's own generator (`Tensor::rand`, `Tensor::randn`) seeded with
//!   `tch::manual_seed(seed)`. Fast and on any device, but the stream is libtorch's: it
//!   depends on the libtorch version, the device (CPU and CUDA differ), the batch size, and
//!   on anything else in the process drawing from the same global generator in between.
//! - [`PortableNoise`]: a documented stream that any implementation can reproduce bit for
//!   bit from the description below, using only integer arithmetic, IEEE 754 `+ - * /` and
//!   the (correctly rounded) square root in binary64, with no fused multiply-add. It is
//!   also independent of the batch size: sample `j` of a run always sees the same numbers.
//!
//! ## The portable stream
//!
//! **Generator.** SplitMix64 (Steele, Lea and Flood 2014; [`SplitMix64`]): state
//! `s += 0x9E3779B97F4A7C15`, output `z = s; z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9;
//! z = (z ^ (z >> 27)) * 0x94D049BB133111EB; z ^ (z >> 31)` (wrapping u64 arithmetic).
//!
//! **One stream per sample.** Sample `j` (0-based over the whole run, not the batch) has its
//! own generator whose initial state is [`stream_state`]`(seed, j)` =
//! the first output of a SplitMix64 started at `seed ^ (j * 0xD1B54A32D192ED03)` (wrapping).
//! Distinct `j` give distinct states (both steps are bijections). For a tensor of shape
//! `[B, ...]` requested by a source created with first sample `j0`, row `b` (the
//! `numel / B` values of `[b, ...]`, in C order) is drawn from the stream of sample
//! `j0 + b`; rows never share a stream.
//!
//! **Uniform** (f32 in `[0, 1)`): `((u >> 40) as f32) * 2^-24` for the next output `u`
//! (exact: 24 bits).
//!
//! **Gaussian** (f32): Marsaglia's polar method in binary64, by pairs. Draw
//! `a = 2 U1 - 1`, `b = 2 U2 - 1` with `Uk = ((u >> 11) as f64) * 2^-53` from two
//! consecutive outputs; `s = a*a + b*b` (two products, then the sum); if `s >= 1` or
//! `s == 0`, reject both and draw again; else `f = sqrt(-2 * ln(s) / s)` and the pair is
//! `((a * f) as f32, (b * f) as f32)` (round to nearest), `a`'s first. `ln` is
//! [`ln_f64`], a fixed sequence of elementary operations (see there), not the platform's
//! libm, so its bits are reproducible. A row asking for an odd number of values drops the
//! second value of its last pair; nothing is carried over between calls.
//!
//! The first values for seed 0, sample 0 are pinned in the tests (`tests/sample.rs`) as
//! vectors for other implementations.

use tch::{Device, Kind, Tensor};

use crate::dataset::SplitMix64;

/// Where the sampler's random numbers come from. Both methods return `Kind::Float` tensors
/// of the given shape (on any device; the sampler moves them to its own).
pub trait NoiseSource {
    /// Independent U[0, 1) values.
    fn uniform(&mut self, shape: &[i64]) -> Tensor;
    /// Independent N(0, 1) values.
    fn gaussian(&mut self, shape: &[i64]) -> Tensor;
}

/// libtorch's global generator: `Tensor::rand` and `Tensor::randn` on `device`.
///
/// [`TchNoise::new`] calls `tch::manual_seed(seed)`, which reseeds the process-wide
/// generator (CPU and CUDA). The stream therefore depends on the libtorch version and the
/// device, and on every other draw from that generator made while sampling (the model
/// draws nothing in its forward pass). Use [`PortableNoise`] where another implementation
/// must reproduce the numbers.
#[derive(Debug)]
pub struct TchNoise {
    device: Device,
}

impl TchNoise {
    /// Seeds libtorch's global generator with `seed` (reinterpreted as i64) and draws on
    /// `device`.
    pub fn new(seed: u64, device: Device) -> Self {
        tch::manual_seed(seed as i64);
        TchNoise { device }
    }
}

impl NoiseSource for TchNoise {
    fn uniform(&mut self, shape: &[i64]) -> Tensor {
        Tensor::rand(shape, (Kind::Float, self.device))
    }

    fn gaussian(&mut self, shape: &[i64]) -> Tensor {
        Tensor::randn(shape, (Kind::Float, self.device))
    }
}

/// `ln 2` in binary64 (the nearest double, 0x3FE62E42FEFA39EF).
const LN_2: f64 = std::f64::consts::LN_2;

/// Natural logarithm of a positive, finite, normal `x`, by a fixed sequence of IEEE 754
/// operations so that any implementation reproduces its bits:
///
/// 1. `e = ((bits >> 52) & 0x7FF) - 1023`; `m = from_bits((bits & 0x000F_FFFF_FFFF_FFFF) |
///    0x3FF0_0000_0000_0000)` in [1, 2); if `m > SQRT_2` (0x3FF6A09E667F3BCD) then
///    `m = m * 0.5; e = e + 1`, so m is in (0.707, 1.415].
/// 2. `t = (m - 1) / (m + 1)`, `z = t * t`; `p = 1/23`, then for k = 10 down to 0:
///    `p = p * z + 1/(2k + 1)` (each `1/(2k+1)` the binary64 constant `1.0 / (2k+1) as f64`).
/// 3. `ln x = (e as f64) * LN_2 + 2 * t * p`, evaluated as `(e * LN_2) + ((2 * t) * p)`.
///
/// |t| <= 0.1716, so the truncated atanh series is accurate to about 1e-16 relative; the
/// sampler rounds the result to f32 anyway. Values outside the domain are not checked (the
/// polar method only passes `s` in [2^-104, 1)).
pub fn ln_f64(x: f64) -> f64 {
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7FF) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000F_FFFF_FFFF_FFFF) | 0x3FF0_0000_0000_0000);
    if m > std::f64::consts::SQRT_2 {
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

/// The initial SplitMix64 state of sample `j`'s stream for `seed`: the first output of a
/// SplitMix64 started at `seed ^ j * 0xD1B54A32D192ED03` (wrapping multiply).
pub fn stream_state(seed: u64, sample: u64) -> u64 {
    SplitMix64::new(seed ^ sample.wrapping_mul(0xD1B5_4A32_D192_ED03)).next_u64()
}

/// One sample's portable stream: uniforms and polar-method Gaussians as documented in the
/// module description.
pub struct PortableStream {
    rng: SplitMix64,
}

impl PortableStream {
    /// The stream of sample `sample` (global index) for `seed`.
    pub fn new(seed: u64, sample: u64) -> Self {
        PortableStream {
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
            let f = (-2.0 * ln_f64(s) / s).sqrt();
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

/// The portable, batch-independent stream (see the module description): row `b` of every
/// requested tensor comes from the stream of sample `first + b`.
pub struct PortableNoise {
    seed: u64,
    first: u64,
    streams: Vec<PortableStream>,
    device: Device,
}

impl PortableNoise {
    /// Streams for samples `first, first + 1, ...` of the run seeded with `seed`; tensors
    /// are returned on `device` (generated on the CPU).
    pub fn new(seed: u64, first: u64, device: Device) -> Self {
        PortableNoise {
            seed,
            first,
            streams: Vec::new(),
            device,
        }
    }

    fn draw(&mut self, shape: &[i64], gaussian: bool) -> Tensor {
        let numel: i64 = shape.iter().product();
        let rows = shape.first().copied().unwrap_or(1).max(0) as usize;
        let mut data = vec![0f32; numel.max(0) as usize];
        if rows > 0 && !data.is_empty() {
            while self.streams.len() < rows {
                let j = self.first + self.streams.len() as u64;
                self.streams.push(PortableStream::new(self.seed, j));
            }
            let per_row = data.len() / rows;
            for (row, stream) in data.chunks_exact_mut(per_row).zip(&mut self.streams) {
                if gaussian {
                    stream.fill_gaussian(row);
                } else {
                    stream.fill_uniform(row);
                }
            }
        }
        Tensor::from_slice(&data)
            .reshape(shape)
            .to_device(self.device)
    }
}

impl NoiseSource for PortableNoise {
    fn uniform(&mut self, shape: &[i64]) -> Tensor {
        self.draw(shape, false)
    }

    fn gaussian(&mut self, shape: &[i64]) -> Tensor {
        self.draw(shape, true)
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
    fn streams_are_distinct_per_sample() {
        let a: Vec<f32> = (0..8)
            .map({
                let mut s = PortableStream::new(7, 0);
                move |_| s.uniform()
            })
            .collect();
        let b: Vec<f32> = (0..8)
            .map({
                let mut s = PortableStream::new(7, 1);
                move |_| s.uniform()
            })
            .collect();
        assert_ne!(a, b);
    }
}

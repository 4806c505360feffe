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
//! Specified and implemented in `traj_core::rng` (SplitMix64 streams per sample, uniforms
//! from the top 24 bits, Marsaglia's polar method with a fixed-operation `ln`), so the
//! no_std sampler onboard draws the same numbers. For a tensor of shape `[B, ...]` requested
//! by a source created with first sample `j0`, row `b` (the `numel / B` values of `[b, ...]`,
//! in C order) is drawn from the stream of sample `j0 + b`; rows never share a stream.
//!
//! The first values for seed 0, sample 0 are pinned in the tests (`tests/sample.rs`) as
//! vectors for other implementations.

use tch::{Device, Kind, Tensor};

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

pub use traj_core::rng::{NoiseStream as PortableStream, ln_f64, stream_state};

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
        Tensor::from_slice(&data).reshape(shape).to_device(self.device)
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

//! The flat weight format: a trained NCSNv2 in one versioned, checksummed file that is read in
//! place (from flash) without an allocator and without copying.
//!
//! The byte layout, the versioning rules and what a reader must check are specified in
//! `core/src/weights/FORMAT.md`, beside this file, rendered here as [`spec`]. In short: a
//! little-endian header (magic, version, the architecture and `ngf`, the problem family and
//! its row table, the image size, the noise schedule, the dataset scaling), a table
//! of one 32-byte entry per variable in the fixed [`layout`] order (dtype, shape, offset,
//! length), the payloads (f32 or f16, each 16-byte aligned), and a trailing CRC-32 over
//! everything before it.
//!
//! - [`WeightsView`]: `from_bytes` validates a whole file once; then `header()`,
//!   `tensor(i)`, `get(name)` read in place and cannot panic. [`FormatError`] says which check
//!   failed.
//! - [`include_weights!`](crate::include_weights): embeds a file with the 16-byte alignment
//!   the reader needs (`include_bytes!` alone guarantees 1).
//! - [`layout`]: the NCSNv2 variables (names, shapes in units of `ngf`) in file order.
//! - [`format`]: the byte offsets and the header / table encoding, shared with the writer.
//! - [`crc`]: the CRC-32 (zlib's) over header, table and payload.
//! - [`Header`], [`Schedule`], [`Scaling`]: what a file says about the model besides weights;
//!   the writer (`traj-export`) takes the same structs as input.
//! - [`Tensor`], [`TensorData`]: a borrowed view of one variable (f32 or f16, row-major).
//!
//! The writer lives in `traj-export` (`traj_export::flat`).

pub mod crc;
mod error;
#[doc = include_str!("FORMAT.md")]
pub mod spec {}
#[doc(hidden)]
pub mod format;
pub mod layout;
mod view;

pub use error::FormatError;
pub use format::{VERSION, VERSION_1_1, Version, version_for};
pub use layout::{Dim, LAYOUT, LayoutEntry, Shape, TENSOR_COUNT};
pub use view::WeightsView;

pub use crate::family::Family;
use crate::family::{BALLISTIC_PLANAR_ROWS, RowScale};

/// Embeds the weight file at `path` (relative to the invoking source file, as for
/// `include_bytes!`) with the 16-byte alignment [`WeightsView::from_bytes`] requires, and
/// evaluates to a `&'static [u8]`.
///
/// ```ignore
/// static WEIGHTS: &[u8] = traj_core::include_weights!("../model/ngf8-n64-f16.trajw");
/// let view = traj_core::weights::WeightsView::from_bytes(WEIGHTS)?;
/// ```
///
/// Safe code only: the bytes become the sole field of a `#[repr(C, align(16))]` struct, so the
/// struct's alignment is the array's.
#[macro_export]
macro_rules! include_weights {
    ($path:expr $(,)?) => {{
        #[repr(C, align(16))]
        struct Aligned<const N: usize>([u8; N]);
        const LEN: usize = ::core::include_bytes!($path).len();
        static ALIGNED: Aligned<LEN> = Aligned(*::core::include_bytes!($path));
        let bytes: &'static [u8] = &ALIGNED.0;
        bytes
    }};
}

/// The network architecture a file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Architecture {
    /// NCSNv2 (ermongroup/ncsnv2, the branch for images other than 28 x 28) with the
    /// variables of [`layout`].
    Ncsnv2,
}

impl Architecture {
    /// The code stored in the header.
    pub const fn code(self) -> u16 {
        match self {
            Architecture::Ncsnv2 => 1,
        }
    }

    /// The architecture for a header code, or `None` for an unknown one.
    pub const fn from_code(code: u16) -> Option<Self> {
        match code {
            1 => Some(Architecture::Ncsnv2),
            _ => None,
        }
    }
}

/// How the weights are stored. Readers compute in f32 either way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Dtype {
    /// IEEE 754 binary32, bit-exact copies of the training weights.
    F32,
    /// IEEE 754 binary16, each weight rounded once (to nearest, ties to even) at export.
    F16,
}

impl Dtype {
    /// The code stored in the header and the tensor table.
    pub const fn code(self) -> u16 {
        match self {
            Dtype::F32 => 1,
            Dtype::F16 => 2,
        }
    }

    /// The dtype for a stored code, or `None` for an unknown one.
    pub const fn from_code(code: u16) -> Option<Self> {
        match code {
            1 => Some(Dtype::F32),
            2 => Some(Dtype::F16),
            _ => None,
        }
    }

    /// Bytes per element (4 or 2).
    pub const fn size(self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::F16 => 2,
        }
    }
}

/// The geometric noise levels and the annealed Langevin settings the model was trained and is
/// meant to be sampled with (host `NoiseSchedule` and `LangevinConfig`). Sigmas are in the
/// scaled units of the image (data in [0, 1]).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Schedule {
    /// sigma_1, the largest noise level (> `sigma_min`, finite).
    pub sigma_max: f64,
    /// sigma_L, the smallest noise level (> 0).
    pub sigma_min: f64,
    /// L, the number of levels (>= 2).
    pub levels: u32,
    /// T, Langevin steps per level (>= 1).
    pub steps_per_level: u32,
    /// The Langevin step size scale epsilon (> 0, finite); the step at level i is
    /// `eps * sigma_i^2 / sigma_L^2`.
    pub eps: f64,
    /// Whether sampling ends with one denoising step at sigma_L (Tweedie).
    pub denoise: bool,
}

impl Schedule {
    /// sigma_i for `level` in `0..levels` (0 is sigma_max), geometric in f64 exactly as the
    /// host computes it: `sigma_max * exp(i * ln(sigma_min / sigma_max) / (L - 1))`. `None`
    /// for a level out of range or a schedule with fewer than 2 levels.
    pub fn sigma(&self, level: u32) -> Option<f64> {
        if self.levels < 2 || level >= self.levels {
            return None;
        }
        let ratio = libm::log(self.sigma_min / self.sigma_max) / f64::from(self.levels - 1);
        Some(self.sigma_max * libm::exp(ratio * f64::from(level)))
    }
}

/// A closed interval `[min, max]` (`max > min`).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Range {
    /// The lower end.
    pub min: f64,
    /// The upper end.
    pub max: f64,
}

/// How the dataset maps trajectories to the image: the time scale and the family's five ranges
/// (which rows use which range is the family's row table, [`Family::rows`]). For the ballistic
/// family (host `dataset::Scaling`): row 0 is `t / t_max_s`, rows 1-4 are
/// `(v - min) / (max - min)` for x, y, vx, vy, row 5 is zero.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Scaling {
    /// The time of flight that maps to 1 in row 0, seconds (> 0).
    pub t_max_s: f64,
    /// The family's ranges ([`Family::ranges`]); ballistic: t (s), x (km), y (km), vx (km/s),
    /// vy (km/s), in that order ([`Scaling::T`] .. [`Scaling::VY`]).
    pub ranges: [Range; 5],
}

impl Scaling {
    /// Index of the time range in [`Scaling::ranges`] (s).
    pub const T: usize = 0;
    /// Index of the x range (km).
    pub const X: usize = 1;
    /// Index of the y range (km).
    pub const Y: usize = 2;
    /// Index of the vx range (km/s).
    pub const VX: usize = 3;
    /// Index of the vy range (km/s).
    pub const VY: usize = 4;

    /// The image value of the physical value `v` of row `row`: `v / t_max_s` for the time
    /// row ([`Scaling::T`], `v` in s), `(v - min) / (max - min)` for rows 1-4 (km, km/s), in
    /// f64 and then rounded to f32; 0 for any other row (the image's zero padding row).
    ///
    /// The one definition of the dataset's scaling: the dataset writer, the conditioning and
    /// the samplers all scale through it.
    pub fn scale(&self, row: usize, v: f64) -> f32 {
        match BALLISTIC_PLANAR_ROWS.get(row) {
            Some(spec) => self.scale_as(spec.scale, v) as f32,
            None => 0.0,
        }
    }

    /// The physical value of the image value `v` of row `row`, the inverse of
    /// [`Scaling::scale`] in f64: `v * t_max_s` for the time row (s), `min + v (max - min)`
    /// for rows 1-4 (km, km/s); 0 for any other row.
    pub fn unscale(&self, row: usize, v: f64) -> f64 {
        match BALLISTIC_PLANAR_ROWS.get(row) {
            Some(spec) => self.unscale_as(spec.scale, v),
            None => 0.0,
        }
    }

    /// The image value, in f64, of the physical value `v` of a row that any family scales as
    /// `scale` ([`Family::rows`]): 0, `v / t_max_s`, or `(v - min) / (max - min)` with the
    /// row's range (0 for a range index past the five).
    pub fn scale_as(&self, scale: RowScale, v: f64) -> f64 {
        match scale {
            RowScale::Zero => 0.0,
            RowScale::Time => v / self.t_max_s,
            RowScale::MinMax { range } => match self.ranges.get(usize::from(range)) {
                Some(r) => (v - r.min) / (r.max - r.min),
                None => 0.0,
            },
        }
    }

    /// The inverse of [`Scaling::scale_as`]: 0, `s * t_max_s` or `min + s (max - min)`.
    pub fn unscale_as(&self, scale: RowScale, s: f64) -> f64 {
        match scale {
            RowScale::Zero => 0.0,
            RowScale::Time => s * self.t_max_s,
            RowScale::MinMax { range } => match self.ranges.get(usize::from(range)) {
                Some(r) => r.min + s * (r.max - r.min),
                None => 0.0,
            },
        }
    }
}

/// What a weight file says besides the weights: enough to build the network and sample from it
/// without any other file. The writer takes this as input; the reader returns it validated.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Header {
    /// The network architecture.
    pub architecture: Architecture,
    /// The problem family: what the image's rows are ([`Family::rows`]); 1.0 files are all
    /// [`Family::BallisticPlanar`].
    pub family: Family,
    /// The filter count f (>= 1, at most [`MAX_NGF`]).
    pub ngf: u32,
    /// Image channels (1).
    pub channels: u32,
    /// Image rows: the family's row count (6 for ballistic planar: t, x, y, vx, vy and a zero
    /// row).
    pub rows: u32,
    /// Image columns, the trajectory nodes n (even, >= 2).
    pub nodes: u32,
    /// The noise schedule.
    pub schedule: Schedule,
    /// The dataset scaling.
    pub scaling: Scaling,
    /// Optimiser steps the weights were trained for (informational).
    pub train_steps: u64,
    /// The requests the training data spanned (1.2; `None` in older files and where not
    /// recorded): a command may refuse requests outside it.
    pub window: Option<Window>,
}

/// The departures and times of flight a model's training data spanned.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Window {
    /// The first departure, days since 2000-01-01 (MJD2000).
    pub depart_first_mjd2000: f64,
    /// The last departure, MJD2000 (>= the first).
    pub depart_last_mjd2000: f64,
    /// The shortest time of flight, s (> 0).
    pub tof_min_s: f64,
    /// The longest time of flight, s (>= the shortest).
    pub tof_max_s: f64,
}

impl Window {
    /// Whether the window is well formed: finite, ordered, times of flight positive.
    pub fn is_valid(&self) -> bool {
        let finite = [
            self.depart_first_mjd2000,
            self.depart_last_mjd2000,
            self.tof_min_s,
            self.tof_max_s,
        ]
        .iter()
        .all(|v| v.is_finite());
        finite
            && self.depart_last_mjd2000 >= self.depart_first_mjd2000
            && self.tof_min_s > 0.0
            && self.tof_max_s >= self.tof_min_s
    }

    /// Whether a departure (MJD2000) and a time of flight (s) lie inside, ends included.
    pub fn contains(&self, depart_mjd2000: f64, tof_s: f64) -> bool {
        (self.depart_first_mjd2000..=self.depart_last_mjd2000).contains(&depart_mjd2000)
            && (self.tof_min_s..=self.tof_max_s).contains(&tof_s)
    }
}

/// The largest `ngf` a file may declare: keeps every shape and offset far inside `u32`
/// (`ngf = 1024` is already 1.9 G parameters).
pub const MAX_NGF: u32 = 1024;

/// A borrowed view of one variable's values, row-major, in the file's dtype.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TensorData<'a> {
    /// f32 values.
    F32(&'a [f32]),
    /// f16 values (widen with [`Tensor::get`] or [`Tensor::widen_into`]).
    F16(&'a [half::f16]),
}

/// One variable of a weight file: its shape and its values in place.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tensor<'a> {
    /// The dimensions, outermost first.
    pub shape: Shape,
    /// `shape.numel()` values, row-major.
    pub data: TensorData<'a>,
}

/// [`Tensor::widen_into`] was given a buffer of the wrong length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct LengthError {
    /// The tensor's element count.
    pub expected: usize,
    /// The buffer's length.
    pub actual: usize,
}

impl core::fmt::Display for LengthError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "weights: buffer holds {} values, the tensor has {}",
            self.actual, self.expected
        )
    }
}

impl core::error::Error for LengthError {}

impl<'a> Tensor<'a> {
    /// The number of values.
    pub fn len(&self) -> usize {
        match self.data {
            TensorData::F32(d) => d.len(),
            TensorData::F16(d) => d.len(),
        }
    }

    /// True for a tensor without values (never the case for an NCSNv2 variable).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The stored dtype.
    pub fn dtype(&self) -> Dtype {
        match self.data {
            TensorData::F32(_) => Dtype::F32,
            TensorData::F16(_) => Dtype::F16,
        }
    }

    /// Value `i` (row-major) as f32 (f16 widened exactly), or `None` past the end.
    pub fn get(&self, i: usize) -> Option<f32> {
        match self.data {
            TensorData::F32(d) => d.get(i).copied(),
            TensorData::F16(d) => d.get(i).map(|h| h.to_f32()),
        }
    }

    /// Copies all values, widened to f32, into `out`, which must hold exactly `len()` values.
    pub fn widen_into(&self, out: &mut [f32]) -> Result<(), LengthError> {
        if out.len() != self.len() {
            return Err(LengthError {
                expected: self.len(),
                actual: out.len(),
            });
        }
        match self.data {
            TensorData::F32(d) => out.copy_from_slice(d),
            TensorData::F16(d) => {
                for (o, h) in out.iter_mut().zip(d) {
                    *o = h.to_f32();
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;

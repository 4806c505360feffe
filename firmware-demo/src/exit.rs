//! Exit codes: how a run ends, reported to the host through semihosting (QEMU exits with the
//! code, so `echo $?` after QEMU and the host test see it).
//!
//! 1 is left out on purpose: QEMU itself exits 1 when it fails to start, and a timeout
//! (`timeout`) gives 124; neither may be mistaken for a firmware verdict.

use traj_core::conditioning::ConditionError;
use traj_core::langevin::SampleError;
use traj_core::metrics::MetricError;
use traj_core::nn::NnError;
use traj_core::weights::FormatError;

use crate::config::ConditionInputError;

/// The process exit code of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
#[repr(u8)]
pub enum ExitCode {
    /// Every trajectory was generated and checked.
    Success = 0,
    /// The embedded weights failed validation (header, table, CRC, finite weights) or do not
    /// describe a network this code can build.
    BadWeights = 2,
    /// A value became NaN or infinite during sampling or in a trajectory.
    NonFinite = 3,
    /// A static buffer is smaller than the weights' network needs (the weights declare a
    /// larger `ngf` or more nodes than the firmware was built for).
    BufferTooSmall = 4,
    /// Any other error (sampler settings, the network refusing a sigma, a metric failing).
    Other = 5,
    /// A panic (a bug: no input should cause one).
    Panic = 6,
    /// The build-time condition of the conditioned mode (`TRAJ_DEPART`, `TRAJ_TOF_DAYS`) is
    /// unusable: only one of them set, a date or number that does not parse, a time of flight
    /// that is not positive, or a date outside the ephemeris.
    BadCondition = 7,
}

/// Why a run failed; each variant carries the typed error from `traj-core` for the log.
#[derive(Clone, Copy, Debug, PartialEq, defmt::Format)]
pub enum Failure {
    /// `WeightsView::from_bytes` rejected the embedded file.
    Weights(FormatError),
    /// The file is valid but the network cannot be built from it.
    Network(NnError),
    /// The weights need larger buffers than the static ones (f32 values).
    Buffers {
        /// Which buffer.
        what: &'static str,
        /// The values the weights' network needs.
        needed: usize,
        /// The values the buffer holds.
        got: usize,
    },
    /// Sampling stopped.
    Sample(SampleError),
    /// The DRN could not be computed.
    Metric(MetricError),
    /// `TRAJ_DEPART` / `TRAJ_TOF_DAYS` could not be turned into a condition.
    Condition(ConditionInputError),
    /// `conditioning::known_entries` (or the misses' ephemeris) refused the condition.
    Known(ConditionError),
}

impl Failure {
    /// The exit code that reports this failure.
    pub fn exit_code(&self) -> ExitCode {
        match self {
            Failure::Weights(_) => ExitCode::BadWeights,
            Failure::Network(NnError::Length { .. } | NnError::ScratchTooSmall { .. }) => ExitCode::BufferTooSmall,
            Failure::Network(_) => ExitCode::BadWeights,
            Failure::Buffers { .. } => ExitCode::BufferTooSmall,
            Failure::Sample(SampleError::NonFinite { .. }) => ExitCode::NonFinite,
            Failure::Sample(SampleError::Length { .. }) => ExitCode::BufferTooSmall,
            Failure::Sample(SampleError::Network(NnError::Length { .. } | NnError::ScratchTooSmall { .. })) => {
                ExitCode::BufferTooSmall
            }
            Failure::Sample(_) => ExitCode::Other,
            Failure::Metric(MetricError::NonFinite) => ExitCode::NonFinite,
            Failure::Metric(_) => ExitCode::Other,
            Failure::Condition(_) => ExitCode::BadCondition,
            Failure::Known(ConditionError::Length { .. }) => ExitCode::BufferTooSmall,
            Failure::Known(_) => ExitCode::BadCondition,
        }
    }
}

/// Ends the run: QEMU exits with `code` (semihosting `SYS_EXIT_EXTENDED`, which
/// `semihosting::process::exit` uses on 32-bit Arm and which QEMU 7.2 implements; the older
/// `SYS_EXIT` of `cortex-m-semihosting` can only say success or failure).
pub fn exit(code: ExitCode) -> ! {
    semihosting::process::exit(code as i32)
}

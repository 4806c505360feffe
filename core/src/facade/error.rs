//! The facade's one error type.

use core::fmt;

use crate::conditioning::ConditionError;
use crate::corrector::CorrectorError;
use crate::ephemeris::EphemerisError;
use crate::family::WrongFamily;
use crate::langevin::SampleError;
use crate::metrics::MetricError;
use crate::nn::NnError;
use crate::weights::FormatError;

/// Why a facade call failed. Each variant wraps the error of the module that refused, or
/// names the buffer that does not fit.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum Error {
    /// The weight file did not pass its checks (magic, version, CRC-32, shapes, ...).
    Weights(FormatError),
    /// The network could not be set up from the file, or a forward pass failed.
    Network(NnError),
    /// The model is of another problem family than the call needs.
    Family(WrongFamily),
    /// The model has `model` nodes, the buffers are for `buffers`.
    Nodes {
        /// Nodes of the model's header.
        model: usize,
        /// Nodes `N` of the [`Trajectory<N>`](crate::Trajectory) the buffers are for.
        buffers: usize,
    },
    /// A caller-supplied buffer is shorter than the call needs.
    BufferTooSmall {
        /// Which buffer: `"sampler scratch"` or `"refiner workspace"`.
        what: &'static str,
        /// Values needed.
        needed: usize,
        /// Values given.
        got: usize,
    },
    /// The departure date or time of flight is unusable.
    Condition(ConditionError),
    /// Sampling failed (bad settings, or a value became NaN or infinite).
    Sample(SampleError),
    /// The trajectory could not be checked (shape, non-finite values, propagation).
    Metric(MetricError),
    /// The refinement did not converge, or refused its input. For `NotConverged` and
    /// `Singular` the trajectory holds the best iterate.
    Refine(CorrectorError),
    /// The ephemeris refused a date (outside 1800-2050).
    Ephemeris(EphemerisError),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Weights(e) => write!(f, "the weight file is not usable: {e}"),
            Error::Network(e) => write!(f, "the network failed: {e}"),
            Error::Family(e) => e.fmt(f),
            Error::Nodes { model, buffers } => {
                write!(f, "the model has {model} nodes but the buffers are for {buffers}")
            }
            Error::BufferTooSmall { what, needed, got } => {
                write!(f, "the {what} holds {got} values but {needed} are needed")
            }
            Error::Condition(e) => write!(f, "the condition is not usable: {e}"),
            Error::Sample(e) => write!(f, "sampling failed: {e}"),
            Error::Metric(e) => write!(f, "the trajectory could not be checked: {e}"),
            Error::Refine(e) => write!(f, "the refinement failed: {e}"),
            Error::Ephemeris(e) => write!(f, "the ephemeris refused the date: {e}"),
        }
    }
}

impl core::error::Error for Error {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Error::Weights(e) => Some(e),
            Error::Network(e) => Some(e),
            Error::Family(e) => Some(e),
            Error::Condition(e) => Some(e),
            Error::Sample(e) => Some(e),
            Error::Metric(e) => Some(e),
            Error::Refine(e) => Some(e),
            Error::Ephemeris(e) => Some(e),
            Error::Nodes { .. } | Error::BufferTooSmall { .. } => None,
        }
    }
}

macro_rules! from {
    ($($source:ty => $variant:ident),* $(,)?) => {$(
        impl From<$source> for Error {
            fn from(e: $source) -> Self {
                Error::$variant(e)
            }
        }
    )*};
}

from!(
    FormatError => Weights,
    NnError => Network,
    WrongFamily => Family,
    ConditionError => Condition,
    SampleError => Sample,
    MetricError => Metric,
    CorrectorError => Refine,
    EphemerisError => Ephemeris,
);

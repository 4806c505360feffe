//! The low-thrust model mode's request and its guess (the `low-thrust-model` feature): a
//! held-out minimum-fuel Earth->Mars rendezvous, one guess sampled onboard from the embedded
//! low-thrust model (`traj_models::low_thrust`, f16) with the few-step path
//! `traj_core::lowthrust::guess::FEW_STEP`, and the solver's options for a warm start.
//!
//! This file depends on nothing but `traj-core`, so the host test
//! (`tests/tests/firmware_low_thrust.rs`) includes it with `#[path]` and draws and solves
//! exactly what the firmware does: one definition, no copy to drift.

use traj_core::edm;
use traj_core::ephemeris::Body;
use traj_core::langevin::{Known, SampleError};
use traj_core::lowthrust::guess::{self, GuessError};
use traj_core::lowthrust::{Objective, Problem, ProblemError, Shooting, SolveOptions, Spacecraft};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::weights::Scaling;

/// The request's departure, MJD2000 days (2005-06-23 14:24), off the training grid's days.
pub const DEPART_MJD2000: f64 = 2000.6;

/// The request's time of flight, days, off the training grid's 2.5-day steps. pykep 3.0.1
/// solves this request to 1230.5064340613 kg (`tests/data/low_thrust/held_out.json`).
pub const TOF_DAYS: f64 = 398.7;

/// The guess's noise: stream `(SEED, INDEX)` of the portable generator.
pub const SEED: u64 = 1;

/// See [`SEED`].
pub const INDEX: u64 = 0;

/// The model's filters and nodes (`traj_models::low_thrust`: ngf 8, 32 nodes).
pub const NGF: usize = 8;

/// See [`NGF`].
pub const NODES: usize = 32;

/// f32 values of one low-thrust image, `[16, 32]`.
pub const IMAGE_LEN: usize = guess::ROWS * NODES;

/// f32 values of the sampler's scratch: the network's and the few-step sampler's buffers
/// with guidance.
pub const SCRATCH_LEN: usize = edm::scratch_len_rows(NGF, guess::ROWS, NODES, true);

/// The request: Earth to Mars, the dataset's spacecraft (1500 kg, 0.6 N, Isp 3000 s), least
/// propellant.
pub fn problem() -> Result<Problem, ProblemError> {
    Problem::between_bodies(
        Body::Earth,
        Body::Mars,
        DEPART_MJD2000,
        TOF_DAYS * 86_400.0,
        Spacecraft::DEFAULT,
        Objective::Fuel,
    )
}

/// The solver's options for a model's guess: the smoothing continuation from eps 0.1 down to
/// 1e-5 (as `traj low-thrust generate --refine` solves it).
pub fn options() -> SolveOptions {
    SolveOptions {
        eps_start: 0.1,
        ..SolveOptions::default()
    }
}

/// Why no guess was drawn.
#[derive(Debug)]
pub enum DrawError {
    /// The request's known entries or the start could not be built (the model's scaling).
    Guess(GuessError),
    /// The sampler failed.
    Sample(SampleError),
}

impl core::fmt::Display for DrawError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DrawError::Guess(e) => write!(f, "the guess: {e}"),
            DrawError::Sample(e) => write!(f, "sampling: {e}"),
        }
    }
}

/// One guess for `shooting`'s request from `net` (scaling `scaling`): the few-step path with
/// the request's entries held (in `values` and `known`, `IMAGE_LEN` each), sampled into
/// `image` with `scratch` (`SCRATCH_LEN`), and its first column as the solver's start.
pub fn draw(
    net: &Ncsnv2<'_>,
    scaling: &Scaling,
    shooting: &Shooting,
    values: &mut [f32],
    known: &mut [bool],
    scratch: &mut [f32],
    image: &mut [f32],
) -> Result<[f64; 9], DrawError> {
    guess::known_entries(shooting, scaling, values, known).map_err(DrawError::Guess)?;
    let hold = Known {
        values,
        known,
        guidance: guess::FEW_STEP_GUIDANCE,
        shift: None,
    };
    let mut stream = NoiseStream::new(SEED, INDEX);
    edm::sample(net, &guess::FEW_STEP, None, Some(hold), &mut stream, scratch, image).map_err(DrawError::Sample)?;
    guess::start_from_image(shooting, scaling, image).map_err(DrawError::Guess)
}

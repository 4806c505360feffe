//! Refinement of a guess into a converged transfer, in the caller's workspace.

use crate::constants::MU_SUN_KM3_S2;
use crate::corrector::{self, Boundary, Outcome, Settings, TwoBody};

use super::{Error, Trajectory};

/// Multiple shooting on trajectories of `N` nodes under the Sun's two-body gravity
/// ([`crate::corrector::refine`]: damped Newton on the DRN's defects, banded Jacobian from
/// RK8 state transition matrices), in a workspace of [`Refiner::workspace_len`] f64 values
/// that it holds for its lifetime.
#[derive(Debug)]
pub struct Refiner<'s, const N: usize> {
    work: &'s mut [f64],
    settings: Settings,
}

impl<'s, const N: usize> Refiner<'s, N> {
    /// f64 values of the workspace ([`crate::corrector::workspace_len`]; 4,540 for 64 nodes,
    /// 36,320 bytes).
    pub const fn workspace_len() -> usize {
        corrector::workspace_len(N)
    }

    /// A refiner working in `work` (at least [`Refiner::workspace_len`] values), with
    /// [`Settings::default`] (RK8, 2 steps per half segment, 30 iterations, DRN 1e-10).
    ///
    /// Errors: [`Error::BufferTooSmall`].
    pub fn new(work: &'s mut [f64]) -> Result<Self, Error> {
        let needed = Self::workspace_len();
        let got = work.len();
        let work = work.get_mut(..needed).ok_or(Error::BufferTooSmall {
            what: "refiner workspace",
            needed,
            got,
        })?;
        Ok(Refiner {
            work,
            settings: Settings::default(),
        })
    }

    /// The same refiner with other solver settings.
    pub fn with_settings(self, settings: Settings) -> Self {
        Refiner { settings, ..self }
    }

    /// The solver settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Refines `traj` in place under `boundary`: [`Boundary::Ephemeris`] for a guess made for
    /// a departure date and time of flight (its ends go onto Earth and Mars, its times onto
    /// `0 ..= tof_s`); [`Boundary::KeepEndpoints`] to keep its own ends and times (call
    /// [`Trajectory::make_node_times_uniform`] first, as `traj refine` does).
    ///
    /// On success `traj` is the converged transfer. Errors: [`Error::Refine`]; for
    /// `NotConverged` and `Singular` `traj` holds the best iterate.
    pub fn refine(&mut self, traj: &mut Trajectory<N>, boundary: Boundary) -> Result<Outcome, Error> {
        let dynamics = TwoBody { mu: MU_SUN_KM3_S2 };
        Ok(corrector::refine(
            &dynamics,
            traj.as_mut_slice(),
            N,
            boundary,
            &self.settings,
            self.work,
        )?)
    }
}

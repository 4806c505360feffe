//! Guesses for a chosen departure date and time of flight: traj-core's sampler with the known
//! entries held (inpainting, `traj_core::conditioning`), and the checks a mission designer
//! wants of each guess against the boundary conditions asked for.
//!
//! For a request (departure `d`, MJD2000 days; time of flight `T`, s) and a guess `[5, n]`:
//! - `earth_miss_km = |r_0 - r_Earth(d)|`, `mars_miss_km = |r_{n-1} - r_Mars(d + T)|`
//!   (planar, `traj_core::metrics::PlanetEnds`, the one endpoint check); with both ends held
//!   they are the f32 rounding of the scaled image (~10 km), with the departure only the Mars
//!   miss says whether the model found Mars;
//! - `tof_error_s = t_{n-1} - t_0 - T`;
//! - DRN (Kepler, the paper's metric) and the paper's Lambert dv of the guess's own ends;
//! - `target_dv1_scaled`, `target_dv2_scaled`: the guess's end velocities against the Lambert
//!   arc of the requested ends (Earth at `d`, Mars at `d + T`), over 30 km/s.

use std::fmt;

use traj_core::conditioning::{self, Condition, ConditionError, Ends};
use traj_core::constants::{DRN_VELOCITY_SCALE_KM_S, MU_SUN_KM3_S2};
use traj_core::ephemeris::EphemerisError;
use traj_core::lambert::{self, Direction, LambertError};
use traj_core::langevin::Known;
use traj_core::metrics::{self, MetricError, PlanetEnds, Propagator, TrajectoryView};
use traj_core::state::Vec2;
use traj_core::weights::WeightsView;

use crate::sample::core_engine::{CoreSampler, CoreSamples, EngineError, Kernels, sample_core_with};

/// Why guesses could not be made or checked.
#[derive(Debug)]
pub enum GenerateError {
    /// A request for no guesses.
    NoGuesses,
    /// The request cannot be held in the weights' scaled image (`ConditionError`: a date
    /// outside the ephemeris, a time of flight the scaling cannot hold).
    Condition(ConditionError),
    /// A planet's position at a date outside the ephemeris' years.
    Ephemeris(EphemerisError),
    /// No Lambert arc joins the requested ends.
    Lambert(LambertError),
    /// A guess the metrics refuse: `what` was measured (its shape, DRN or Lambert dv).
    Metric {
        /// What was measured.
        what: &'static str,
        /// Why it failed.
        source: MetricError,
    },
    /// The sampler failed.
    Sample(EngineError),
}

impl fmt::Display for GenerateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GenerateError::NoGuesses => write!(f, "at least one guess is needed"),
            GenerateError::Condition(e) => write!(f, "{e}"),
            GenerateError::Ephemeris(e) => write!(f, "{e}"),
            GenerateError::Lambert(e) => write!(f, "Lambert: {e}"),
            GenerateError::Metric { what, source } => write!(f, "{what}: {source}"),
            GenerateError::Sample(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for GenerateError {}

impl From<ConditionError> for GenerateError {
    fn from(e: ConditionError) -> Self {
        GenerateError::Condition(e)
    }
}

impl From<EphemerisError> for GenerateError {
    fn from(e: EphemerisError) -> Self {
        GenerateError::Ephemeris(e)
    }
}

/// What to generate.
#[derive(Clone, Copy, Debug)]
pub struct Request {
    /// The boundary conditions (departure MJD2000 days, time of flight s, ends held).
    pub condition: Condition,
    /// Guesses.
    pub count: usize,
    /// Seed of the noise streams (guess `j` uses stream `j`).
    pub seed: u64,
    /// The sampler and its schedule.
    pub sampler: CoreSampler,
    /// Where the chains start: noise, or the polar-interpolation guess of the requested ends
    /// plus noise (the EDM sampler only).
    pub start: Start,
    /// Reconstruction-guidance weight (`traj_core::langevin::Known::guidance`; 0 =
    /// replacement only).
    pub guidance: f32,
    /// Hold the known end positions by shifting the whole denoised path
    /// (`traj_core::conditioning::EndShift`; the few-step sampler only) instead of replacing them
    /// alone.
    pub shift: bool,
    /// Worker threads.
    pub threads: usize,
    /// The network code: batched (fast) or exact (the firmware's, bit for bit).
    pub kernels: Kernels,
}

/// Where the chains of a [`Request`] start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Noise around the middle of the data's range.
    Noise,
    /// The polar-interpolation guess of the requested ends (`refine::polar`) plus noise at
    /// the path's first level (SDEdit).
    Polar,
}

/// The polar-interpolation guess of `condition`'s requested ends (Earth at departure, Mars at
/// arrival) as a scaled image `[6, n]` of `view`'s scaling (`conditioning::polar_guess`).
pub fn polar_image(view: &WeightsView<'_>, condition: &Condition) -> Result<Vec<f32>, GenerateError> {
    let mut image = vec![0f32; 6 * view.header().nodes as usize];
    conditioning::polar_guess(&view.header().scaling, condition, &mut image)?;
    Ok(image)
}

/// The known entries of `condition` for the weights' scaling and node count.
pub fn known_entries(view: &WeightsView<'_>, condition: &Condition) -> Result<(Vec<f32>, Vec<bool>), GenerateError> {
    let n = view.header().nodes as usize;
    let (mut values, mut known) = (vec![0f32; 6 * n], vec![false; 6 * n]);
    conditioning::known_entries(&view.header().scaling, condition, &mut values, &mut known)?;
    Ok((values, known))
}

/// Samples `request.count` guesses `[count, 5, n]` (dataset units) holding the request's
/// known entries, on the core engine.
pub fn generate(
    view: &WeightsView<'_>,
    request: &Request,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<CoreSamples, GenerateError> {
    if request.count == 0 {
        return Err(GenerateError::NoGuesses);
    }
    let (values, known) = known_entries(view, &request.condition)?;
    let known = Known {
        values: &values,
        known: &known,
        guidance: request.guidance,
        shift: request
            .shift
            .then(|| conditioning::EndShift::of(&view.header().scaling)),
    };
    let start = match request.start {
        Start::Noise => None,
        Start::Polar => Some(polar_image(view, &request.condition)?),
    };
    sample_core_with(
        view,
        &request.sampler,
        Some(known),
        start.as_deref(),
        request.seed,
        request.count,
        request.threads,
        request.kernels,
        progress,
    )
    .map_err(GenerateError::Sample)
}

/// How one guess meets the boundary conditions asked for (module docs).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct GuessCheck {
    /// Distance of the first node from Earth at departure, km.
    pub earth_miss_km: f64,
    /// Distance of the last node from Mars at arrival, km.
    pub mars_miss_km: f64,
    /// The guess's time of flight minus the requested one, s.
    pub tof_error_s: f64,
    /// DRN with Kepler propagation.
    pub drn: f64,
    /// The paper's scaled Lambert dv at departure (the guess's own ends).
    pub dv1_scaled: f64,
    /// The same at arrival.
    pub dv2_scaled: f64,
    /// Departure velocity against the Lambert arc of the requested ends, over 30 km/s.
    pub target_dv1_scaled: f64,
    /// Arrival velocity against the same arc, over 30 km/s.
    pub target_dv2_scaled: f64,
}

/// The requested ends: Earth at departure, Mars at arrival (km), and the Lambert velocities
/// (km/s) of the zero-revolution prograde arc between them.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    /// Earth at departure and Mars at arrival, km.
    pub ends: PlanetEnds,
    /// Lambert departure velocity, km/s.
    pub v1_km_s: Vec2,
    /// Lambert arrival velocity, km/s.
    pub v2_km_s: Vec2,
    /// Prograde transfer angle, degrees.
    pub angle_deg: f64,
}

impl Target {
    /// The requested ends of `depart_mjd2000` + `tof_s`.
    pub fn of(depart_mjd2000: f64, tof_s: f64) -> Result<Target, GenerateError> {
        let ends = PlanetEnds::at(depart_mjd2000, tof_s)?;
        let (r1_km, r2_km) = (ends.earth_km, ends.mars_km);
        let sol =
            lambert::solve(r1_km, r2_km, tof_s, MU_SUN_KM3_S2, Direction::Prograde).map_err(GenerateError::Lambert)?;
        let angle_deg = lambert::transfer_angle_rad(r1_km, r2_km, Direction::Prograde).to_degrees();
        Ok(Target {
            ends,
            v1_km_s: sol.v1,
            v2_km_s: sol.v2,
            angle_deg,
        })
    }
}

/// Checks one guess `[5, n]` against `target` and the requested time of flight `tof_s`.
pub fn check(traj: &[f64], n: usize, target: &Target, tof_s: f64) -> Result<GuessCheck, GenerateError> {
    let metric = |what: &'static str| move |source| GenerateError::Metric { what, source };
    let view = TrajectoryView::new(traj, n).map_err(metric("shape"))?;
    let drn = metrics::drn(&view, &Propagator::Kepler).map_err(metric("DRN"))?;
    let own = metrics::lambert_comparison(&view).map_err(metric("Lambert"))?;
    let node = |k: usize| {
        (
            Vec2::new(traj[n + k], traj[2 * n + k]),
            Vec2::new(traj[3 * n + k], traj[4 * n + k]),
        )
    };
    let ((r0, v0), (r1, v1)) = (node(0), node(n - 1));
    let miss = target.ends.miss(r0, r1);
    Ok(GuessCheck {
        earth_miss_km: miss.earth_miss_km,
        mars_miss_km: miss.mars_miss_km,
        tof_error_s: traj[n - 1] - traj[0] - tof_s,
        drn,
        dv1_scaled: own.dv1_scaled,
        dv2_scaled: own.dv2_scaled,
        target_dv1_scaled: (v0 - target.v1_km_s).norm() / DRN_VELOCITY_SCALE_KM_S,
        target_dv2_scaled: (v1 - target.v2_km_s).norm() / DRN_VELOCITY_SCALE_KM_S,
    })
}

/// The name of `ends` in tables and JSON.
pub fn ends_name(ends: Ends) -> &'static str {
    match ends {
        Ends::Neither => "neither",
        Ends::Departure => "departure",
        Ends::Both => "both",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use traj_core::constants::DAY_S;

    #[test]
    fn bad_requests_and_guesses_get_their_typed_errors() {
        // 2060 lies outside the ephemeris' 1800-2050.
        let late = 60.0 * 365.25;
        assert!(matches!(
            Target::of(late, 200.0 * DAY_S),
            Err(GenerateError::Ephemeris(_))
        ));
        assert!(matches!(Target::of(2053.0, 0.0), Err(GenerateError::Lambert(_))));
        let target = Target::of(2053.0, 200.0 * DAY_S).unwrap();
        // A guess of the wrong length is refused by the metrics' view, with what was measured.
        let e = check(&[0.0; 7], 64, &target, 200.0 * DAY_S).unwrap_err();
        assert!(matches!(e, GenerateError::Metric { what: "shape", .. }), "{e:?}");
        assert!(e.to_string().starts_with("shape: "), "{e}");
    }
}

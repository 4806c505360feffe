//! A low-thrust rendezvous request in SI units, its validation, and the non-dimensional units
//! the solver works in.

use super::dynamics::{Objective, Params};
use crate::ephemeris::{self, Body};

/// pykep 3's solar gravitational parameter (DE440), m^3/s^2: the default for low-thrust
/// problems, so that their final masses compare with pykep's.
pub const MU_SUN_PYKEP_M3_S2: f64 = 1.327_124_400_412_794_2e20;

/// Standard gravity, m/s^2 (the `g0` of `Isp g0`).
pub const G0_M_S2: f64 = 9.80665;

/// The astronomical unit of IAU 2012 Resolution B1, m: the length unit of the solver.
pub const AU_M: f64 = 149_597_870_700.0;

/// A low-thrust spacecraft.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spacecraft {
    /// Initial (wet) mass, kg.
    pub m0_kg: f64,
    /// Maximum thrust, N.
    pub thrust_n: f64,
    /// Specific impulse, s.
    pub isp_s: f64,
}

impl Spacecraft {
    /// The craft of pykep's Pontryagin notebooks and of the dataset: 1500 kg, 0.6 N, 3000 s.
    pub const DEFAULT: Spacecraft = Spacecraft {
        m0_kg: 1500.0,
        thrust_n: 0.6,
        isp_s: 3000.0,
    };
}

/// What the spacecraft must meet at the end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Arrival {
    /// A fixed state (for a free final time, the transversality condition is `H(tf) = 0`).
    Fixed,
    /// A body of the ephemeris, departure at `depart_mjd2000` (days): for a free final time
    /// the target moves, and `H(tf) = lambda_r . v_T + lambda_v . a_T` (two-body `a_T`).
    Body {
        /// The body met at arrival.
        body: Body,
        /// Departure epoch, days since 2000-01-01 00:00.
        depart_mjd2000: f64,
    },
}

/// A rendezvous request: heliocentric ecliptic J2000, SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Problem {
    /// Gravitational parameter of the Sun, m^3/s^2.
    pub mu_m3_s2: f64,
    /// Standard gravity for `Isp g0`, m/s^2.
    pub g0_m_s2: f64,
    /// The spacecraft.
    pub craft: Spacecraft,
    /// Time of flight, s (for [`Objective::Time`], the first guess of the free final time).
    pub tof_s: f64,
    /// What is minimised.
    pub objective: Objective,
    /// Position at departure, m.
    pub r0_m: [f64; 3],
    /// Velocity at departure, m/s.
    pub v0_m_s: [f64; 3],
    /// Position at arrival, m (at `tof_s`; for a moving target, recomputed at the free time).
    pub rf_m: [f64; 3],
    /// Velocity at arrival, m/s.
    pub vf_m_s: [f64; 3],
    /// Whether the arrival state is fixed or a body's.
    pub arrival: Arrival,
}

/// Which field of a [`Problem`] is wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ProblemError {
    /// `mu_m3_s2` is not a positive finite number.
    Mu,
    /// `g0_m_s2` is not a positive finite number.
    G0,
    /// `m0_kg` is not a positive finite number.
    Mass,
    /// `thrust_n` is not a positive finite number.
    Thrust,
    /// `isp_s` is not a positive finite number.
    Isp,
    /// `tof_s` is not a positive finite number.
    TimeOfFlight,
    /// A state component is NaN or infinite, or a position is zero.
    State,
    /// The arrival body's epoch lies outside the ephemeris.
    Epoch,
}

impl core::fmt::Display for ProblemError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            ProblemError::Mu => "mu_m3_s2 must be a positive finite number",
            ProblemError::G0 => "g0_m_s2 must be a positive finite number",
            ProblemError::Mass => "m0_kg must be a positive finite number",
            ProblemError::Thrust => "thrust_n must be a positive finite number",
            ProblemError::Isp => "isp_s must be a positive finite number",
            ProblemError::TimeOfFlight => "tof_days must be a positive finite number",
            ProblemError::State => "the states must be finite, with non-zero positions",
            ProblemError::Epoch => "the arrival epoch lies outside the ephemeris (1800-2050)",
        })
    }
}

impl core::error::Error for ProblemError {}

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

impl Problem {
    /// pykep's case A, the default request of its Cartesian mass-optimal notebook (pykep
    /// 3.0.1's `pontryagin_cartesian_mass`): minimum fuel in 250 days to a fixed state,
    /// [`Spacecraft::DEFAULT`], pykep's `mu` and `g0`. pykep's best final mass is
    /// 1259.9008822 kg.
    pub const PYKEP_CASE_A: Problem = Problem {
        mu_m3_s2: MU_SUN_PYKEP_M3_S2,
        g0_m_s2: G0_M_S2,
        craft: Spacecraft::DEFAULT,
        tof_s: 250.0 * 86_400.0,
        objective: Objective::Fuel,
        r0_m: [34110913367.783306, -139910016918.87585, -14037825669.025244],
        v0_m_s: [29090.9902134693, 10000.390168313803, 1003.3858682643288],
        rf_m: [-159018773159.22266, -18832495968.945133, 15781467087.350443],
        vf_m_s: [2781.182556622003, -28898.40730995848, -483.4533989771214],
        arrival: Arrival::Fixed,
    };

    /// A rendezvous with `to` after leaving `from` at `depart_mjd2000` (days) with time of
    /// flight `tof_s`, both states from the ephemeris (3-D), pykep's `mu` and `g0`.
    pub fn between_bodies(
        from: Body,
        to: Body,
        depart_mjd2000: f64,
        tof_s: f64,
        craft: Spacecraft,
        objective: Objective,
    ) -> Result<Problem, ProblemError> {
        if !positive(tof_s) {
            return Err(ProblemError::TimeOfFlight);
        }
        let s0 = ephemeris::state(from, depart_mjd2000).map_err(|_| ProblemError::Epoch)?;
        let sf =
            ephemeris::state(to, depart_mjd2000 + tof_s / crate::constants::DAY_S).map_err(|_| ProblemError::Epoch)?;
        let p = Problem {
            mu_m3_s2: MU_SUN_PYKEP_M3_S2,
            g0_m_s2: G0_M_S2,
            craft,
            tof_s,
            objective,
            r0_m: s0.r_m.into(),
            v0_m_s: s0.v_m_s.into(),
            rf_m: sf.r_m.into(),
            vf_m_s: sf.v_m_s.into(),
            arrival: Arrival::Body {
                body: to,
                depart_mjd2000,
            },
        };
        p.validate()?;
        Ok(p)
    }

    /// Checks every field; the first wrong one is named.
    pub fn validate(&self) -> Result<(), ProblemError> {
        if !positive(self.mu_m3_s2) {
            return Err(ProblemError::Mu);
        }
        if !positive(self.g0_m_s2) {
            return Err(ProblemError::G0);
        }
        if !positive(self.craft.m0_kg) {
            return Err(ProblemError::Mass);
        }
        if !positive(self.craft.thrust_n) {
            return Err(ProblemError::Thrust);
        }
        if !positive(self.craft.isp_s) {
            return Err(ProblemError::Isp);
        }
        if !positive(self.tof_s) {
            return Err(ProblemError::TimeOfFlight);
        }
        let all = [self.r0_m, self.v0_m_s, self.rf_m, self.vf_m_s];
        if all.iter().flatten().any(|x| !x.is_finite())
            || self.r0_m.iter().all(|&x| x == 0.0)
            || self.rf_m.iter().all(|&x| x == 0.0)
        {
            return Err(ProblemError::State);
        }
        if let Arrival::Body { depart_mjd2000, .. } = self.arrival
            && !(ephemeris::FIRST_MJD2000..=ephemeris::LAST_MJD2000).contains(&depart_mjd2000)
        {
            return Err(ProblemError::Epoch);
        }
        Ok(())
    }

    /// The solver's units for this problem.
    pub fn units(&self) -> Units {
        Units::new(self.mu_m3_s2, self.craft.m0_kg)
    }
}

/// Non-dimensional units as pykep's Pontryagin classes use them: length `L` = 1 AU, `mu` = 1,
/// mass `MASS` = the initial mass, time `TIME = sqrt(L^3 / mu)`, speed `VEL = L / TIME`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Units {
    /// Length unit, m.
    pub length_m: f64,
    /// Time unit, s.
    pub time_s: f64,
    /// Speed unit, m/s.
    pub speed_m_s: f64,
    /// Mass unit, kg.
    pub mass_kg: f64,
}

impl Units {
    /// The units for `mu_m3_s2` and a mass unit of `mass_kg`.
    pub fn new(mu_m3_s2: f64, mass_kg: f64) -> Units {
        let time_s = libm::sqrt(AU_M * AU_M * AU_M / mu_m3_s2);
        Units {
            length_m: AU_M,
            time_s,
            speed_m_s: AU_M / time_s,
            mass_kg,
        }
    }

    /// The system's constants for `problem` at smoothing `eps` and multiplier `l0`.
    pub fn params(&self, problem: &Problem, eps: f64, l0: f64) -> Params {
        let acc = self.speed_m_s / self.time_s;
        Params {
            mu: 1.0,
            c1: problem.craft.thrust_n / (self.mass_kg * acc),
            c2: problem.craft.isp_s * problem.g0_m_s2 / self.speed_m_s,
            eps,
            l0,
            objective: problem.objective,
        }
    }

    /// Position and velocity (m, m/s) in units.
    pub fn scale_state(&self, r_m: &[f64; 3], v_m_s: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
        let mut r = [0.0; 3];
        let mut v = [0.0; 3];
        for i in 0..3 {
            r[i] = r_m[i] / self.length_m;
            v[i] = v_m_s[i] / self.speed_m_s;
        }
        (r, v)
    }
}

//! # traj-core
//!
//! `no_std`, allocation-free building blocks for generating and checking ballistic
//! Earth->Mars transfer guesses onboard a spacecraft.
//!
//! ## Architecture
//!
//! ```text
//!   time ──► ephemeris ──► (planar projection) ──► lambert ──► dataset rows (host)
//!                                   │                 ▲
//!                                   ▼                 │
//!   kepler (exact, universal variables) ◄── metrics ──┘  (DRN, EDRN, Lambert dv, endpoints)
//!   rk     (fixed-step RK4 / RK8, any f(t, y))  ◄──┘
//!
//!   weights (flat file, in place) ──► nn (NCSNv2 forward) ──► langevin, edm ◄── rng
//!   ephemeris ──► conditioning (known entries for a date and TOF) ──┘ (inpainting)
//!                                                                │
//!                                       guesses [5, n] (s, km, km/s) ──► metrics
//!                                                                │
//!                                            corrector (multiple shooting, rk + STM) ──► converged transfer
//! ```
//!
//! - [`time`]: calendar dates and MJD2000 (days since 2000-01-01 00:00).
//! - [`ephemeris`]: JPL approximate Keplerian elements (Standish, 1800-2050) for the
//!   Earth-Moon barycentre and Mars, heliocentric ecliptic J2000, metres and m/s.
//! - [`kepler`]: exact two-body propagation in the plane by universal variables.
//! - [`rk`]: fixed-step Runge-Kutta (RK4 and the 8th-order DOP853 propagation formula) for
//!   any dynamics `f(t, y)`, with two-body dynamics supplied.
//! - [`lambert`]: planar Izzo (2015) Lambert solver with the orbit normal fixed to +z.
//! - [`metrics`]: the paper's DRN and EDRN, the Lambert comparison and endpoint misses.
//! - [`weights`]: the versioned, checksummed flat weight format, read in place without copying.
//! - [`nn`]: the NCSNv2 score network and its kernels, f32 arithmetic on f32 or f16 weights, in
//!   caller-supplied memory.
//! - [`rng`]: the portable random stream (SplitMix64 per sample, polar-method Gaussians) that
//!   the host and the firmware share bit for bit.
//! - [`langevin`]: annealed Langevin sampling on [`nn`] with the schedule of the weights
//!   header, optionally holding known entries (inpainting), and unscaling to the dataset's
//!   units.
//! - [`edm`]: few-step sampling along a chosen noise path (Euler or Heun with churn), each step
//!   from the image's own noise level measured on its padding row: the paper's quality in 39
//!   evaluations instead of 1,736, the firmware's default.
//! - [`conditioning`]: the entries a departure date and time of flight fix (the time row, Earth
//!   at departure, optionally Mars at arrival), for inpainting, and the polar-interpolation
//!   guess of those ends.
//! - [`corrector`]: multiple shooting that refines a guess into a converged transfer (damped
//!   Newton on the DRN's defects, banded Jacobian from RK state transition matrices).
//!
//! ## Conventions
//! Every function states its units. Kepler, RK and Lambert work in any consistent units
//! (length L, time s, `mu` in L^3/s^2); the ephemeris returns SI (m, m/s); the metrics take
//! trajectories in the dataset's units (s, km, km/s). All constants live in [`constants`].
//!
//! Nothing here allocates or panics on bad input: every fallible function returns a typed
//! error.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod conditioning;
pub mod constants;
pub mod corrector;
pub mod edm;
pub mod ephemeris;
pub mod kepler;
pub mod lambert;
pub mod langevin;
pub mod metrics;
pub mod nn;
pub mod rk;
pub mod rng;
pub mod state;
pub mod time;
pub mod weights;

pub use state::{PlanarState, Vec2};

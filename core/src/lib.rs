//! # traj-core
//!
//! `no_std`, allocation-free building blocks for generating and checking ballistic
//! Earth->Mars transfer guesses onboard a spacecraft.
//!
//! Load the weights, generate a guess for a departure date and time of flight, check it, and
//! refine it into a converged transfer (here with the shipped model, ngf 8, 64 nodes, in f16;
//! onboard the weights sit in flash and the buffers are statics):
//!
//! ```
//! use traj_core::conditioning::{Condition, Ends};
//! use traj_core::corrector::Boundary;
//! use traj_core::time::CalendarDate;
//! use traj_core::{Method, Model, Refiner, Sampler, Trajectory};
//!
//! const N: usize = 64;
//! let model = Model::from_bytes(traj_models::f16_bytes())?;
//!
//! let mut scratch = vec![0.0f32; Sampler::<N>::scratch_len(Method::FewStep, model.ngf())];
//! let mut sampler = Sampler::<N>::new(&model, Method::FewStep, &mut scratch)?;
//! let condition = Condition {
//!     depart_mjd2000: CalendarDate::parse("2005-08-15")?.to_mjd2000(),
//!     tof_s: 200.0 * 86_400.0,
//!     ends: Ends::Both,
//! };
//! let mut guess = Trajectory::<N>::zeroed();
//! let stats = sampler.guess_for(&condition, 20_260_613, 0, &mut guess)?;
//! assert_eq!(stats.evaluations, 20);
//! let drn = guess.drn()?; // dimensionless, about 1e-3 for a guess, 1e-10 converged
//! let misses = guess.misses(&condition)?; // km from Earth and Mars
//! assert!(drn < 0.1 && misses.earth_km < 1e6);
//!
//! let mut work = vec![0.0f64; Refiner::<N>::workspace_len()];
//! let mut refiner = Refiner::<N>::new(&mut work)?;
//! let outcome = refiner.refine(&mut guess, Boundary::Ephemeris {
//!     depart_mjd2000: condition.depart_mjd2000,
//!     tof_s: condition.tof_s,
//! })?;
//! assert!(outcome.drn <= 1e-10 && guess.drn()? <= 1e-10);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! [`Sampler::guess`] makes an unconditioned guess; refine it with
//! [`Boundary::KeepEndpoints`](corrector::Boundary::KeepEndpoints) after
//! [`Trajectory::make_node_times_uniform`]. The C interface (crate `traj-ffi`) wraps the same
//! calls.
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
//!   family (what a model's image rows are) ──► weights (header: family + row table)
//!   arch (the NCSNv2 tables) ──► weights::layout, nn
//!   weights (flat file, in place) ──► nn (NCSNv2 forward, any family's rows) ──► langevin, edm ◄── rng
//!   ephemeris ──► conditioning (known entries for a date and TOF) ──┘ (inpainting)
//!                                                                │
//!                                       guesses [5, n] (s, km, km/s) ──► metrics
//!                                                                │
//!                                            corrector (multiple shooting, rk + STM) ──► converged transfer
//!
//!   ephemeris (3-D) ──► lowthrust::problem ──► shooting (DOP853 + STM) ──► newton ──► solve (continuation,
//!                                                  ▲                                     checks) ──► optimal
//!                                   costate guess ─┘ (restarts: pykep-style random starts)     low-thrust transfer
//!                                         ▲
//!        langevin (a low-thrust model) ───┘ lowthrust::guess (known entries, first column -> start)
//! ```
//!
//! - [`time`]: calendar dates and MJD2000 (days since 2000-01-01 00:00).
//! - [`ephemeris`]: JPL approximate Keplerian elements (Standish, 1800-2050) for the
//!   Earth-Moon barycentre and Mars, heliocentric ecliptic J2000, metres and m/s.
//! - [`kepler`]: exact two-body propagation in the plane by universal variables.
//! - [`rk`]: fixed-step Runge-Kutta (RK4 and the 8th-order DOP853 propagation formula) for
//!   any dynamics `f(t, y)`, with two-body dynamics supplied.
//! - [`lambert`]: planar Izzo (2015) Lambert solver with the orbit normal fixed to +z.
//! - [`metrics`]: the paper's DRN and EDRN (one midpoint defect, which the corrector shares),
//!   the Lambert comparison and endpoint misses.
//! - [`family`]: the problem families (ballistic planar, low-thrust) and their images' rows:
//!   name, unit, scaling and range; a weight file names its family, and code of one family
//!   refuses another's model ([`family::WrongFamily`]).
//! - [`arch`]: the NCSNv2 architecture described once (stages, channels in units of ngf,
//!   resampling, dilation); the weight layout, the network here, the ONNX graph and the host's
//!   training model are derived from it.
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
//! - [`lowthrust`]: low-thrust transfers by the indirect method: the 3-D Pontryagin system
//!   (minimum fuel, energy or time), adaptive DOP853 with the variational equations, single
//!   and multiple shooting with a dogleg Newton (Broyden's updates between exact Jacobians)
//!   and pykep's smoothing continuation, the random-start baseline, and the bridge to a
//!   low-thrust model's image ([`lowthrust::guess`]); SI requests, f64, checked against pykep.
//!
//! ## Conventions
//! Every function states its units. Kepler, RK and Lambert work in any consistent units
//! (length L, time s, `mu` in L^3/s^2); the ephemeris returns SI (m, m/s); the metrics take
//! trajectories in the dataset's units (s, km, km/s). All constants live in [`constants`].
//!
//! Nothing here allocates or panics on bad input: every fallible function returns a typed
//! error.
#![cfg_attr(not(any(test, feature = "host-simd")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]
// A library reports through its return values: it never prints or ends the process (its unit
// tests may print).
#![cfg_attr(not(test), deny(clippy::print_stdout, clippy::print_stderr, clippy::exit))]

pub mod arch;
pub mod conditioning;
pub mod constants;
pub mod corrector;
pub mod edm;
pub mod ephemeris;
mod facade;
pub mod family;
pub mod kepler;
pub mod lambert;
pub mod langevin;
pub mod lowthrust;
pub mod metrics;
pub mod nn;
pub mod rk;
pub mod rng;
pub mod state;
pub mod time;
pub mod weights;

pub use facade::{Error, Method, Misses, Model, Refiner, Sampler, Trajectory};
pub use state::{PlanarState, Vec2};

/// The linear-algebra crate of [`Vec2`], [`PlanarState`] and the corrector's
/// [`Dynamics`](corrector::Dynamics) (`State4`, `Mat4`), re-exported so that a caller can
/// implement its own dynamics without depending on a matching nalgebra version.
pub use nalgebra;

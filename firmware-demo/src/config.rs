//! What one run of the firmware does: the seed, the number of trajectories, the sampler, the refinement's preparation and summary, and the trajectory checksum.
//!
//! This file depends on nothing but `traj-core`, so the host test
//! (`tests/tests/firmware_qemu.rs`) includes it with `#[path]` and samples exactly what the
//! firmware samples: one definition, no copy to drift.

use traj_core::Vec2;
use traj_core::conditioning::{Condition, Ends};
use traj_core::constants::DAY_S;
use traj_core::corrector::{CorrectorError, Outcome};
use traj_core::edm::{self, EdmSettings};
use traj_core::ephemeris::EphemerisError;
use traj_core::langevin::{self, Known, SampleError, SampleStats, SamplerSettings};
use traj_core::metrics::PlanetEnds;
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::time::{CalendarDate, TimeError};
use traj_core::weights::{Scaling, Schedule};

/// The seed of every trajectory's noise stream (`NoiseStream::new(SEED, j)` for trajectory
/// `j`), the same convention as the host's `--noise portable`.
pub const SEED: u64 = 20_260_613;

/// Trajectories generated per run: 3 with the reduced CI schedule (seconds in QEMU), 1 with
/// the full schedule (about 47 times the evaluations per trajectory, minutes in QEMU).
pub const fn trajectories(full: bool) -> u32 {
    if full { 1 } else { 3 }
}

/// The noise stream (`NoiseStream::new(SEED, PROBE_STREAM)`) of the score probe: one
/// network evaluation on a uniform image at the smallest sigma, logged as a checksum of its
/// 6 n f32 outputs. The sampled trajectories alone are a weak check of the network under the
/// reduced schedule: one T = 1 step at sigma_max = 10 throws most values far outside [0, 1],
/// so the final clamp hides them, and a difference in a score's last bit rarely survives the
/// f32 update. The probe compares the network's outputs directly.
pub const PROBE_STREAM: u64 = 1 << 32;

/// The filter count the static buffers are sized for: the embedded weights' (`build.rs` sets
/// `TRAJ_FW_NGF` from their header), 8 (the shipped model) where no build script ran (the
/// host test).
pub const NGF: usize = parse_count(option_env!("TRAJ_FW_NGF"), 8);

/// The node count the static buffers are sized for: the embedded weights' (`TRAJ_FW_NODES`),
/// 64 (the shipped model) where no build script ran.
pub const NODES: usize = parse_count(option_env!("TRAJ_FW_NODES"), 64);

/// The decimal count `text`, or `default` without one. A value that is not a decimal count
/// stops the build (a compile-time panic in this const evaluation); `build.rs` writes only
/// counts it read from a valid header.
const fn parse_count(text: Option<&str>, default: usize) -> usize {
    let Some(text) = text else { return default };
    let bytes = text.as_bytes();
    assert!(!bytes.is_empty(), "an empty count from build.rs");
    let (mut i, mut n) = (0, 0usize);
    while i < bytes.len() {
        let d = bytes[i];
        assert!(d.is_ascii_digit(), "a count from build.rs that is not decimal");
        n = n * 10 + (d - b'0') as usize;
        i += 1;
    }
    n
}

/// The sampler of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(target_os = "none", derive(defmt::Format))]
pub enum Sampler {
    /// Annealed Langevin (`langevin::sample`, `langevin::sample_inpainted`).
    Langevin(SamplerSettings),
    /// The few-step sampler (`edm::sample`).
    FewStep(EdmSettings),
}

/// The sampler of a run: the weights' own schedule when `full` (annealed Langevin over every
/// level, the header's T, eps and denoising step); otherwise traj-core's few-step sampler,
/// unconditioned [`EdmSettings::FEW_STEP`] (39 evaluations), conditioned (`known` entries
/// held) [`EdmSettings::FROM_GUESS`] from the polar guess of the requested ends, the ends held
/// by the end shift (20 evaluations). The evaluation counts and the quality of these guesses are in
/// `docs/sampling.md` and `docs/conditioning.md`.
// Inlined so that a build's constants fold the choice and only the sampler it runs is linked.
#[inline(always)]
pub fn sampler(schedule: &Schedule, full: bool, conditioned: bool) -> Sampler {
    match (full, conditioned) {
        (true, _) => Sampler::Langevin(SamplerSettings::from_schedule(schedule)),
        (false, true) => Sampler::FewStep(EdmSettings::FROM_GUESS),
        (false, false) => Sampler::FewStep(EdmSettings::FEW_STEP),
    }
}

impl Sampler {
    /// Score evaluations per trajectory, holding `known` if given.
    pub fn evaluations(&self, schedule: &Schedule, known: Option<&Known<'_>>) -> u64 {
        match (self, known) {
            (Sampler::Langevin(s), Some(k)) => k.evaluations(s, schedule.levels),
            (Sampler::Langevin(s), None) => s.evaluations(schedule.levels),
            (Sampler::FewStep(e), Some(k)) => e.inpainted_evaluations(k.guidance),
            (Sampler::FewStep(e), None) => e.evaluations(),
        }
    }

    /// How this sampler holds the known entries `values` (where `known`) of images scaled by
    /// `scaling`: Langevin with reconstruction guidance ([`Known::guided`]), the few-step
    /// sampler with the end shift ([`Known::shifted`]).
    pub fn known<'a>(&self, scaling: &Scaling, values: &'a [f32], known: &'a [bool]) -> Known<'a> {
        match self {
            Sampler::Langevin(_) => Known::guided(values, known),
            Sampler::FewStep(_) => Known::shifted(values, known, scaling),
        }
    }

    /// Noise levels visited per trajectory.
    pub fn visited_levels(&self, schedule: &Schedule) -> u32 {
        match self {
            Sampler::Langevin(s) => s.visited_levels(schedule.levels),
            Sampler::FewStep(e) => e.steps,
        }
    }

    /// The f32 scratch [`Sampler::sample`] needs for a network of `ngf` filters and `nodes`
    /// nodes, `conditioned` holding known entries as [`Sampler::known`] does (reconstruction
    /// guidance needs more for Langevin; the end shift needs nothing more).
    pub const fn scratch_len(&self, ngf: usize, nodes: usize, conditioned: bool) -> usize {
        match (self, conditioned) {
            (Sampler::Langevin(_), true) => langevin::guided_scratch_len(ngf, nodes),
            (Sampler::Langevin(_), false) => langevin::scratch_len(ngf, nodes),
            (Sampler::FewStep(_), _) => edm::scratch_len(ngf, nodes, false),
        }
    }

    /// Settings that their check refuses, for the firmware's `test-bad-settings` build: no
    /// Langevin step per level, no few-step step.
    #[inline(always)]
    pub fn refused(self) -> Sampler {
        match self {
            Sampler::Langevin(s) => Sampler::Langevin(SamplerSettings {
                steps_per_level: 0,
                ..s
            }),
            Sampler::FewStep(e) => Sampler::FewStep(EdmSettings { steps: 0, ..e }),
        }
    }

    /// Settings that pass their checks but overflow on the first step, for the firmware's
    /// `test-nonfinite` build: Langevin's step `eps sigma_max^2 / sigma_min^2` is infinite,
    /// the few-step sampler's start `sigma_0 z` is infinite in f32.
    #[inline(always)]
    pub fn overflowing(self) -> Sampler {
        match self {
            Sampler::Langevin(s) => Sampler::Langevin(SamplerSettings { eps: f64::MAX, ..s }),
            Sampler::FewStep(e) => Sampler::FewStep(EdmSettings {
                sigma_max: f64::MAX,
                ..e
            }),
        }
    }

    /// One trajectory's scaled image `[6, n]` from `stream`, holding `known` if given; the
    /// few-step sampler starts from `start` (a scaled image) if given, Langevin from noise.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        net: &Ncsnv2<'_>,
        schedule: &Schedule,
        start: Option<&[f32]>,
        known: Option<Known<'_>>,
        stream: &mut NoiseStream,
        scratch: &mut [f32],
        image: &mut [f32],
    ) -> Result<SampleStats, SampleError> {
        match (self, known) {
            (Sampler::Langevin(s), Some(k)) => langevin::sample_inpainted(net, schedule, s, k, stream, scratch, image),
            (Sampler::Langevin(s), None) => langevin::sample(net, schedule, s, stream, scratch, image),
            (Sampler::FewStep(e), known) => edm::sample(net, e, start, known, stream, scratch, image),
        }
    }
}

/// The departure date of the conditioned mode, `YYYY-MM-DD` (or `YYYY-MM-DDTHH:MM:SS`), from
/// the environment at build time (`TRAJ_DEPART=2005-08-15 cargo build --release`; cargo
/// rebuilds when it changes). Parsed at run time by [`condition`].
pub const DEPART: Option<&str> = option_env!("TRAJ_DEPART");

/// The time of flight of the conditioned mode in days (`TRAJ_TOF_DAYS=200`), from the
/// environment at build time, parsed at run time by [`condition`].
pub const TOF_DAYS: Option<&str> = option_env!("TRAJ_TOF_DAYS");

/// Whether this build runs the conditioned mode (either variable set: a build with only one
/// of them exits with the bad-condition code). Sizes the static buffers: the guided scratch
/// and the known-entry buffers exist only in such a build.
pub const CONDITIONED: bool = DEPART.is_some() || TOF_DAYS.is_some();

/// Why the build-time condition (`TRAJ_DEPART`, `TRAJ_TOF_DAYS`) is unusable.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(target_os = "none", derive(defmt::Format))]
pub enum ConditionInputError {
    /// `TRAJ_TOF_DAYS` is set but `TRAJ_DEPART` is not.
    MissingDepart,
    /// `TRAJ_DEPART` is set but `TRAJ_TOF_DAYS` is not.
    MissingTofDays,
    /// `TRAJ_DEPART` is not a date `CalendarDate::parse` accepts.
    Date(TimeError),
    /// `TRAJ_TOF_DAYS` is not a plain decimal number ([`parse_days`]).
    TofDaysSyntax,
    /// `TRAJ_TOF_DAYS` is not finite and positive (days).
    TofDays(f64),
}

/// The condition (both ends fixed) given by `depart` and `tof_days` ([`DEPART`], [`TOF_DAYS`]
/// in the firmware): `None` when neither is set (the unconditioned demo), the departure as
/// MJD2000 (`CalendarDate::to_mjd2000`) and the time of flight `days x 86,400` s as the host's
/// `traj generate --depart --tof-days` computes them. Dates outside the ephemeris (1800-2050)
/// pass here and are refused by `conditioning::known_entries`.
pub fn condition(depart: Option<&str>, tof_days: Option<&str>) -> Result<Option<Condition>, ConditionInputError> {
    let (depart, tof_days) = match (depart, tof_days) {
        (None, None) => return Ok(None),
        (None, Some(_)) => return Err(ConditionInputError::MissingDepart),
        (Some(_), None) => return Err(ConditionInputError::MissingTofDays),
        (Some(d), Some(t)) => (d, t),
    };
    let date = CalendarDate::parse(depart).map_err(ConditionInputError::Date)?;
    let days = parse_days(tof_days).ok_or(ConditionInputError::TofDaysSyntax)?;
    if !(days.is_finite() && days > 0.0) {
        return Err(ConditionInputError::TofDays(days));
    }
    Ok(Some(Condition {
        depart_mjd2000: date.to_mjd2000(),
        tof_s: days * DAY_S,
        ends: Ends::Both,
    }))
}

/// A plain decimal number of days, `digits[.digits]` with at most 15 digits in all (spaces
/// around it allowed), as the f64 nearest to its value: the digits as an exact integer over an
/// exact power of ten, one correctly rounded division, so the same f64 as `str::parse`. `None`
/// for anything else (signs, exponents, more digits). Written here because `str::parse::<f64>`
/// brings 12.6 KB of code and tables into the flash of the conditioned build.
pub fn parse_days(text: &str) -> Option<f64> {
    let text = text.trim();
    let (int, frac) = text.split_once('.').unwrap_or((text, ""));
    let digits = int.len() + frac.len();
    if digits == 0 || digits > 15 || !int.bytes().chain(frac.bytes()).all(|b| b.is_ascii_digit()) {
        return None;
    }
    let value = int
        .bytes()
        .chain(frac.bytes())
        .fold(0u64, |v, b| v * 10 + u64::from(b - b'0'));
    let scale = (0..frac.len()).fold(1u64, |p, _| p * 10);
    Some(value as f64 / scale as f64)
}

/// How far the `[5, n]` trajectory's ends are from the planets: `|r_0 - r_Earth(d)|` and
/// `|r_{n-1} - r_Mars(d + T)|` in km (planar ephemeris, traj-core's
/// [`PlanetEnds`], as `traj generate` checks its guesses).
pub fn misses_km(traj: &[f64], n: usize, condition: &Condition) -> Result<(f64, f64), EphemerisError> {
    let ends = PlanetEnds::at(condition.depart_mjd2000, condition.tof_s)?;
    let at = |k: usize| {
        let v = |row: usize| traj.get(row * n + k).copied().unwrap_or(f64::NAN);
        Vec2::new(v(1), v(2))
    };
    let miss = ends.miss(at(0), at(n.wrapping_sub(1)));
    Ok((miss.earth_miss_km, miss.mars_miss_km))
}

/// What a refinement gave, in the fields the firmware logs and the host test compares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineSummary {
    /// `converged`, or the name of the [`CorrectorError`] variant.
    pub status: &'static str,
    /// Newton iterations taken (for `Singular`, the iteration it happened at; 0 for the input
    /// errors).
    pub iterations: u32,
    /// DRN of the guess (NaN unless converged: the errors do not carry it).
    pub initial_drn: f64,
    /// DRN of the result or of the best iterate (NaN for the input errors).
    pub drn: f64,
    /// The node index of `NonIncreasingTimes` and `ZeroRadius`, else 0.
    pub node: u32,
}

/// The [`RefineSummary`] of a `corrector::refine` result.
pub fn summarize(result: &Result<Outcome, CorrectorError>) -> RefineSummary {
    let s = |status, iterations, drn, node: usize| RefineSummary {
        status,
        iterations,
        initial_drn: f64::NAN,
        drn,
        node: node as u32,
    };
    match *result {
        Ok(o) => RefineSummary {
            status: "converged",
            iterations: o.iterations,
            initial_drn: o.initial_drn,
            drn: o.drn,
            node: 0,
        },
        Err(CorrectorError::NotConverged { iterations, drn }) => s("NotConverged", iterations, drn, 0),
        Err(CorrectorError::Singular { iteration, drn }) => s("Singular", iteration, drn, 0),
        Err(CorrectorError::NonIncreasingTimes { node }) => s("NonIncreasingTimes", 0, f64::NAN, node),
        Err(CorrectorError::ZeroRadius { node }) => s("ZeroRadius", 0, f64::NAN, node),
        Err(CorrectorError::BadShape) => s("BadShape", 0, f64::NAN, 0),
        Err(CorrectorError::NonFinite) => s("NonFinite", 0, f64::NAN, 0),
        Err(CorrectorError::WorkspaceTooSmall { .. }) => s("WorkspaceTooSmall", 0, f64::NAN, 0),
        Err(CorrectorError::BadBoundary(_)) => s("BadBoundary", 0, f64::NAN, 0),
        Err(CorrectorError::Ephemeris(_)) => s("Ephemeris", 0, f64::NAN, 0),
        Err(CorrectorError::Propagation(_)) => s("Propagation", 0, f64::NAN, 0),
        // The error enums are non-exhaustive: a variant added later is still summarized.
        Err(_) => s("Other", 0, f64::NAN, 0),
    }
}

/// FNV-1a (64-bit) over the IEEE 754 bit patterns of `values`, each as 8 little-endian bytes,
/// in order: one number that changes when any bit of any value changes.
pub fn checksum(values: &[f64]) -> u64 {
    values
        .iter()
        .fold(FNV_OFFSET, |h, v| fnv1a(h, &v.to_bits().to_le_bytes()))
}

/// [`checksum`] for f32 values (4 little-endian bytes each).
pub fn checksum_f32(values: &[f32]) -> u64 {
    values
        .iter()
        .fold(FNV_OFFSET, |h, v| fnv1a(h, &v.to_bits().to_le_bytes()))
}

const FNV_OFFSET: u64 = 0xCBF2_9CE4_8422_2325;

fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01B3;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(PRIME);
    }
    h
}

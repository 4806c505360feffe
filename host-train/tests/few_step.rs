//! The few-step sampler (`traj_core::edm`) on the shipped model:
//!
//! 1. Unconditioned, `EdmSettings::FEW_STEP` (39 evaluations): 200 samples reach the paper's
//!    mean-DRN bar (2.83e-3) with no sample off the data (DRN above 0.05), where the
//!    probability-flow ODE at the same budget leaves about half of its samples as noise; the
//!    batched kernels draw the same samples as the exact path to rounding.
//! 2. Conditioned, `EdmSettings::FROM_GUESS` from the polar guess, the ends held by the end
//!    shift (20 evaluations): the guesses reach the paper's mean-DRN bar where replacing the
//!    ends alone does not, every guess refines into the requested transfer in fewer Newton
//!    iterations on average than the polar guess itself needs, and the known ends are held.

use std::path::Path;

use traj_core::conditioning::{Condition, Ends};
use traj_core::constants::DAY_S;
use traj_core::corrector::{Boundary, Settings};
use traj_core::edm::{EdmSettings, NoiseLevel};
use traj_core::metrics::{self, Propagator, TrajectoryView};
use traj_core::time::CalendarDate;
use traj_core::weights::WeightsView;
use traj_export::flat::AlignedBytes;
use traj_host::evaluate::PAPER_BAR;
use traj_host::generate::{self, Request, Start, Target};
use traj_host::refine::refine_all;
use traj_host::sample::core_engine::{CoreSampler, CoreSamples, Kernels, sample_core_with};

fn weights() -> AlignedBytes {
    let raw = std::fs::read(Path::new(traj_models::F32_TRAJW)).expect("the shipped f32 weights");
    AlignedBytes::copy_from(&raw)
}

fn drns(s: &CoreSamples) -> Vec<f64> {
    let n = s.nodes;
    s.trajectories
        .chunks_exact(5 * n)
        .map(|t| {
            TrajectoryView::new(t, n)
                .ok()
                .and_then(|v| metrics::drn(&v, &Propagator::Kepler).ok())
                .unwrap_or(f64::INFINITY)
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn few_step_samples_reach_the_paper_bar_where_the_ode_fails() {
    let bytes = weights();
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let run = |settings: EdmSettings, kernels| {
        sample_core_with(
            &view,
            &CoreSampler::Edm(settings),
            None,
            None,
            7,
            200,
            threads,
            kernels,
            &|_, _, _| {},
        )
        .expect("sampling")
    };
    let few = run(EdmSettings::FEW_STEP, Kernels::Batched);
    assert_eq!(few.evaluations, 39);
    let d = drns(&few);
    let off = d.iter().filter(|&&v| v.is_nan() || v >= 0.05).count();
    eprintln!("few-step: mean DRN {:.3e}, {off} of 200 above 0.05", mean(&d));
    assert!(mean(&d) <= PAPER_BAR.mean_drn, "mean DRN {:e}", mean(&d));
    assert_eq!(off, 0);

    // The same path stepped with the nominal level and no churn (the probability-flow ODE,
    // Heun): the contrast that shows what the measured level does.
    let nominal = EdmSettings {
        level: NoiseLevel::Nominal,
        high: traj_core::edm::Phase {
            churn: 0.0,
            ..EdmSettings::FEW_STEP.high
        },
        ..EdmSettings::FEW_STEP
    };
    let ode = drns(&run(nominal, Kernels::Batched));
    let ode_off = ode.iter().filter(|&&v| v.is_nan() || v >= 0.05).count();
    eprintln!("nominal-level ODE: {ode_off} of 200 above 0.05");
    assert!(
        ode_off >= 40,
        "the ODE left only {ode_off} samples off the data: the contrast is gone"
    );

    // The exact kernels give the same samples to rounding: the mean DRN within 1 %.
    let exact = drns(&run(EdmSettings::FEW_STEP, Kernels::Exact));
    let rel = (mean(&exact) - mean(&d)).abs() / mean(&exact);
    eprintln!("exact kernels: mean DRN {:.4e} ({rel:.1e} apart)", mean(&exact));
    assert!(rel <= 1e-2, "mean DRN {rel:e} apart");
}

/// 16 guesses for 2005-08-15 + 200 d from the polar guess along `EdmSettings::FROM_GUESS`,
/// the ends held by the end shift (`shift`) or by replacement alone: the guesses, their
/// checks and the evaluations per guess.
fn from_guess(view: &WeightsView<'_>, shift: bool) -> (Vec<f64>, Vec<generate::GuessCheck>, u64) {
    let depart = CalendarDate::ymd(2005, 8, 15).expect("date").to_mjd2000();
    let tof_s = 200.0 * DAY_S;
    let request = Request {
        condition: Condition {
            depart_mjd2000: depart,
            tof_s,
            ends: Ends::Both,
        },
        count: 16,
        seed: 3,
        sampler: CoreSampler::Edm(EdmSettings::FROM_GUESS),
        start: Start::Polar,
        guidance: 0.0,
        shift,
        threads: 2,
        kernels: Kernels::Batched,
    };
    let drawn = generate::generate(view, &request, &|_, _, _| {}).expect("sampling");
    let target = Target::of(depart, tof_s).expect("target");
    let n = drawn.nodes;
    let checks = drawn
        .trajectories
        .chunks_exact(5 * n)
        .map(|g| generate::check(g, n, &target, tof_s).expect("check"))
        .collect();
    (drawn.trajectories, checks, drawn.evaluations)
}

#[test]
fn few_step_guesses_from_the_polar_guess_reach_the_bar_beat_it_and_hold_the_ends() {
    let bytes = weights();
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let n = view.header().nodes as usize;
    let (guesses, checks, evaluations) = from_guess(&view, true);
    assert_eq!(evaluations, 20);
    let earth = checks.iter().map(|c| c.earth_miss_km).fold(0.0, f64::max);
    let mars = checks.iter().map(|c| c.mars_miss_km).fold(0.0, f64::max);
    // The ends are the f32 rounding of the scaled image: tens of km at most.
    assert!(earth < 100.0 && mars < 100.0, "misses {earth} / {mars} km");
    let drn = mean(&checks.iter().map(|c| c.drn).collect::<Vec<_>>());
    let (_, replaced, _) = from_guess(&view, false);
    let drn_replaced = mean(&replaced.iter().map(|c| c.drn).collect::<Vec<_>>());
    eprintln!(
        "few-step from polar, 20 evaluations: mean DRN {drn:.3e} with the end shift, {drn_replaced:.3e} replacing the ends alone"
    );
    // The paper's bar, and the shift's gain over replacement (which leaves a kink at the ends).
    assert!(drn <= PAPER_BAR.mean_drn, "mean DRN {drn:e}");
    assert!(
        drn < 0.5 * drn_replaced,
        "shift {drn:e} vs replacement {drn_replaced:e}"
    );

    let depart = CalendarDate::ymd(2005, 8, 15).expect("date").to_mjd2000();
    let boundary = Boundary::Ephemeris {
        depart_mjd2000: depart,
        tof_s: 200.0 * DAY_S,
    };
    let mut guesses = guesses;
    let refined = refine_all(&mut guesses, n, boundary, &Settings::default(), 2, &|_, _| {}).expect("not interrupted");
    let converged = refined.iter().filter(|r| r.converged).count();
    let iterations = mean(&refined.iter().map(|r| f64::from(r.iterations)).collect::<Vec<_>>());
    let ends = traj_host::refine::Ends::of(&vec![0.0; 5 * n], n, boundary).expect("ends");
    let mut polar = traj_host::refine::polar(&ends);
    let from_polar = traj_host::refine::refine_one(&mut polar, n, boundary, &Settings::default());
    eprintln!(
        "few-step from polar: {converged}/16 converged, {iterations:.2} iterations; the polar guess {} ({})",
        from_polar.iterations, from_polar.converged
    );
    assert_eq!(converged, 16);
    assert!(from_polar.converged);
    assert!(
        iterations < f64::from(from_polar.iterations),
        "{iterations} vs polar {}",
        from_polar.iterations
    );
}

#[test]
fn requests_a_sampler_cannot_serve_get_typed_errors() {
    use traj_core::langevin::{Known, OdeMethod, SamplerSettings};
    use traj_host::sample::core_engine::EngineError;
    let bytes = weights();
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let n = view.header().nodes as usize;
    let start = vec![0.5f32; 6 * n];
    let (values, mask) = (vec![0.5f32; 6 * n], vec![false; 6 * n]);
    let known = Known {
        values: &values,
        known: &mask,
        guidance: 0.0,
        shift: None,
    };
    let langevin = CoreSampler::Langevin(SamplerSettings::from_schedule(&view.header().schedule));
    let ode = CoreSampler::Ode {
        level_every: 10,
        method: OdeMethod::Euler,
    };
    let run = |sampler: &CoreSampler, known, start| {
        sample_core_with(&view, sampler, known, start, 0, 1, 1, Kernels::Exact, &|_, _, _| {})
    };
    let e = run(&langevin, None, Some(&start[..])).expect_err("a start image needs the few-step sampler");
    assert!(matches!(e, EngineError::Unsupported(_)), "{e:?}");
    let e = run(&ode, Some(known), None).expect_err("the ODE does not inpaint");
    assert!(matches!(e, EngineError::Unsupported(_)), "{e:?}");
    // A start image of the wrong length reaches the sampler, which refuses it for sample 0.
    let e = run(&CoreSampler::Edm(EdmSettings::FROM_GUESS), None, Some(&start[..7])).expect_err("a short start image");
    assert!(matches!(e, EngineError::Sample { first: 0, end: 1, .. }), "{e:?}");
    assert!(e.to_string().starts_with("sample 0: "), "{e}");
}

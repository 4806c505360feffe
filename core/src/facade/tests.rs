//! The facade against the modules it wraps, on the shipped model.

use super::*;
use crate::corrector::{self, Boundary};
use crate::edm::{self, EdmSettings};
use crate::langevin;
use crate::rng::NoiseStream;

const N: usize = 64;

fn model() -> Model<'static> {
    Model::from_bytes(traj_models::f16_bytes()).expect("the shipped model loads")
}

#[test]
fn an_unconditioned_guess_is_the_few_step_sampler_bit_for_bit() {
    let model = model();
    let mut scratch = vec![0.0; Sampler::<N>::scratch_len(Method::FewStep, model.ngf())];
    let mut sampler = Sampler::<N>::new(&model, Method::FewStep, &mut scratch).unwrap();
    let mut guess = Trajectory::<N>::zeroed();
    let stats = sampler.guess(7, 3, &mut guess).unwrap();
    assert_eq!(stats.evaluations, sampler.evaluations(false));

    let net = model.network();
    let mut raw_scratch = vec![0.0; edm::scratch_len(8, N, false)];
    let mut image = vec![0.0; 6 * N];
    let mut stream = NoiseStream::new(7, 3);
    edm::sample(
        net,
        &EdmSettings::FEW_STEP,
        None,
        None,
        &mut stream,
        &mut raw_scratch,
        &mut image,
    )
    .unwrap();
    let mut traj = vec![0.0; 5 * N];
    langevin::unscale(&model.header().scaling, &image, &mut traj).unwrap();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(guess.as_slice()), bits(&traj));

    // Refined with uniform times and the guess's own ends, as `traj refine` does.
    let mut work = vec![0.0; Refiner::<N>::workspace_len()];
    let mut refiner = Refiner::<N>::new(&mut work).unwrap();
    assert!(guess.make_node_times_uniform());
    let outcome = refiner.refine(&mut guess, Boundary::KeepEndpoints).unwrap();
    assert!(outcome.drn <= 1e-10 && outcome.initial_drn > 1e-6, "{outcome:?}");
    assert!(guess.drn().unwrap() <= 1e-10);
}

#[test]
fn buffers_of_the_wrong_size_are_refused_at_construction() {
    let model = model();
    let needed = Sampler::<N>::scratch_len(Method::FewStep, model.ngf());
    let mut short = vec![0.0; needed - 1];
    match Sampler::<N>::new(&model, Method::FewStep, &mut short) {
        Err(Error::BufferTooSmall {
            what: "sampler scratch",
            needed: n,
            got,
        }) => assert_eq!((n, got), (needed, needed - 1)),
        other => panic!("{other:?}"),
    }
    let mut scratch = vec![0.0; Sampler::<32>::scratch_len(Method::Full, model.ngf())];
    match Sampler::<32>::new(&model, Method::Full, &mut scratch) {
        Err(Error::Nodes { model: 64, buffers: 32 }) => {}
        other => panic!("{other:?}"),
    }
    let mut work = vec![0.0; corrector::workspace_len(N) - 1];
    assert!(matches!(
        Refiner::<N>::new(&mut work),
        Err(Error::BufferTooSmall {
            what: "refiner workspace",
            ..
        })
    ));
    let mut bytes = traj_models::f16_bytes().to_vec();
    bytes.truncate(100);
    let err = Model::from_bytes(&bytes).unwrap_err();
    assert!(matches!(err, Error::Weights(_)), "{err:?}");
    assert!(err.to_string().starts_with("the weight file is not usable: "), "{err}");
}

#[test]
fn a_conditioned_guess_starts_at_the_planets_and_a_bad_date_is_a_typed_error() {
    use crate::conditioning::{Condition, Ends};
    let model = model();
    let mut scratch = vec![0.0; Sampler::<N>::scratch_len(Method::FewStep, model.ngf())];
    let mut sampler = Sampler::<N>::new(&model, Method::FewStep, &mut scratch).unwrap();
    let mut guess = Trajectory::<N>::zeroed();
    let condition = Condition {
        depart_mjd2000: 2_053.0,
        tof_s: 200.0 * 86_400.0,
        ends: Ends::Both,
    };
    let stats = sampler.guess_for(&condition, 1, 0, &mut guess).unwrap();
    assert_eq!((stats.evaluations, sampler.evaluations(true)), (20, 20));
    let misses = guess.misses(&condition).unwrap();
    // Held ends come back to within the f32 rounding of the scaled image (tens of km on a
    // 5e8 km range).
    assert!(
        misses.earth_km < 1e3 && misses.mars_km < 1e3 && misses.tof_error_s.abs() < 1e3,
        "{misses:?}"
    );
    let mut lost = guess;
    lost.as_mut_slice()[N] = f64::NAN; // x of the first node
    assert!(matches!(
        lost.misses(&condition),
        Err(Error::Metric(crate::metrics::MetricError::NonFinite))
    ));
    let late = Condition {
        depart_mjd2000: 20_000.0,
        ..condition
    };
    assert!(matches!(
        sampler.guess_for(&late, 1, 0, &mut guess),
        Err(Error::Condition(_))
    ));
}

#[test]
fn the_full_method_is_annealed_langevin_on_the_weights_schedule_bit_for_bit() {
    let model = model();
    let mut scratch = vec![0.0; Sampler::<N>::scratch_len(Method::Full, model.ngf())];
    let mut sampler = Sampler::<N>::new(&model, Method::Full, &mut scratch).unwrap();
    let mut guess = Trajectory::<N>::zeroed();
    let stats = sampler.guess(11, 0, &mut guess).unwrap();
    assert_eq!(stats.evaluations, sampler.evaluations(false));

    let h = model.header();
    let settings = langevin::SamplerSettings::from_schedule(&h.schedule);
    assert_eq!(stats.evaluations, settings.evaluations(h.schedule.levels));
    let mut raw_scratch = vec![0.0; langevin::scratch_len(8, N)];
    let mut image = vec![0.0; 6 * N];
    let mut stream = NoiseStream::new(11, 0);
    langevin::sample(
        model.network(),
        &h.schedule,
        &settings,
        &mut stream,
        &mut raw_scratch,
        &mut image,
    )
    .unwrap();
    let mut traj = vec![0.0; 5 * N];
    langevin::unscale(&h.scaling, &image, &mut traj).unwrap();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(guess.as_slice()), bits(&traj));
}

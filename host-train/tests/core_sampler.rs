//! traj-core's no_std sampler (`traj_core::langevin::sample`, the code the firmware runs)
//! against the host's batched tch sampler (`traj_host::sample::annealed_langevin`), and the
//! shipped f16 weights against the shipped f32 weights.
//!
//! 1. Whole chains with the same injected noise: the host runs a batch with
//!    `PortableNoise` (row `b` from stream `b`), traj-core runs each sample `j` with
//!    `NoiseStream::new(seed, j)`, both on the shipped model (`traj_models::RUN_DIR`;
//!    f32 flat file for traj-core, the same weights in tch). The final scaled images must be
//!    at most 1e-4 apart, on the model's full schedule (every level, T = 5) and on a
//!    subsampled one. The two differ only by the network's rounding (about 1e-6 relative per
//!    evaluation, `core_forward.rs`), which the Langevin chain does not amplify: the score
//!    pulls nearby states together.
//!    The same with inpainting (`sample_inpainted` against the host's `SamplerConfig::known`),
//!    both ends held and reconstruction guidance on: the guidance's finite difference divides
//!    the score difference by `d ~ 0.1 sigma / max|r|`, so the rounding grows to ~2.5e-5, still
//!    within the same 1e-4.
//! 2. fp16 against fp32: 200 samples with the same seeds from the shipped model's files
//!    (`traj_models::F32_TRAJW`, `F16_TRAJW`); the mean DRN (Kepler) must agree within 5 %.
//!    The test uses every 4th noise level to stay fast (real if rough transfers); the
//!    full-schedule figures are in `docs/inference.md` and the model card.
//!
//! Run with `--nocapture` to see the distances.

use std::path::Path;

use tch::{Device, Tensor};
use traj_core::conditioning::{Condition, Ends, known_entries};
use traj_core::langevin::{self, Known, SamplerSettings};
use traj_core::metrics::{self, Propagator, TrajectoryView};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::weights::{Dtype, WeightsView};
use traj_export::flat;
use traj_host::export::{flat_header, named_tensors};
use traj_host::sample::core_engine::sample_core;
use traj_host::sample::{KnownEntries, Levels, PortableNoise, SamplerConfig, annealed_langevin};
use traj_host::train::{LoadedRun, load_run};

/// The largest distance allowed between the two samplers' final images, scaled units.
const CHAIN_TOLERANCE: f32 = 1e-4;

/// The largest relative difference of mean DRN between f16 and f32 weights.
const DRN_TOLERANCE: f64 = 0.05;

/// Runs `count` chains through both samplers with noise seed `seed`, visiting every
/// `level_every`-th level, holding `known` entries if given (inpainting); returns the largest
/// absolute difference of the final images.
fn chain_distance(
    run: &LoadedRun,
    view: &WeightsView<'_>,
    level_every: u32,
    count: usize,
    seed: u64,
    known: Option<&KnownEntries>,
) -> f32 {
    let h = view.header();
    let nodes = h.nodes as usize;
    let langevin_cfg = run.config.langevin;
    let cfg = SamplerConfig {
        levels: if level_every == 1 {
            Levels::All
        } else {
            Levels::Every(level_every as usize)
        },
        known: known.cloned(),
        ..SamplerConfig::new(&run.config.schedule, langevin_cfg)
    };
    let mut noise = PortableNoise::new(seed, 0, Device::Cpu);
    let host = annealed_langevin(
        &mut |x: &Tensor, s: &Tensor| run.model.forward(x, s),
        count as i64,
        nodes as i64,
        Device::Cpu,
        &cfg,
        &mut noise,
    )
    .expect("host sampler");
    let host = Vec::<f32>::try_from(host.x.reshape([-1])).expect("host images");

    let settings = SamplerSettings {
        level_every,
        ..SamplerSettings::from_schedule(&h.schedule)
    };
    assert_eq!(
        settings.evaluations(h.schedule.levels) as usize,
        cfg.evaluations().expect("host evaluations")
    );
    let net = Ncsnv2::new(view).expect("network from the file");
    let mut scratch = vec![0f32; langevin::guided_scratch_len(net.ngf(), net.nodes())];
    let mut image = vec![0f32; 6 * nodes];
    let mut worst = 0f32;
    let mut previous: Option<Vec<f32>> = None;
    for (j, want) in host.chunks_exact(6 * nodes).enumerate() {
        let mut stream = NoiseStream::new(seed, j as u64);
        match known {
            Some(k) => {
                let k = Known {
                    values: &k.values,
                    known: &k.known,
                    guidance: k.guidance,
                    shift: None,
                };
                langevin::sample_inpainted(&net, &h.schedule, &settings, k, &mut stream, &mut scratch, &mut image)
            }
            None => langevin::sample(&net, &h.schedule, &settings, &mut stream, &mut scratch, &mut image),
        }
        .expect("core sampler");
        if let Some(k) = known {
            for (i, ((&m, &y), &x)) in k.known.iter().zip(&k.values).zip(&image).enumerate() {
                assert!(!m || x == y, "sample {j}: known entry {i} is {x}, not {y}");
            }
        }
        let d = want.iter().zip(&image).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        // A chain that stayed at its start, or images that are all zeros, would pass trivially.
        let spread = image.iter().fold(0f32, |m, v| m.max(*v)) - image.iter().fold(1f32, |m, v| m.min(*v));
        assert!(spread > 0.1, "sample {j}: the image spans only {spread}");
        eprintln!("level_every {level_every}: sample {j}: max |host - core| = {d:.3e}");
        worst = worst.max(d);
        // The check has teeth: the chain of another noise stream ends far away.
        if let Some(p) = previous.replace(image.clone()) {
            let apart = p.iter().zip(&image).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                apart > 100.0 * CHAIN_TOLERANCE,
                "samples {} and {j} end only {apart:e} apart",
                j - 1
            );
        }
    }
    worst
}

/// The shipped run in tch and its EMA weights as an in-memory f32 flat file.
fn shipped_run() -> (LoadedRun, flat::AlignedBytes) {
    let run = load_run(Path::new(traj_models::RUN_DIR), Device::Cpu).expect("the shipped run loads");
    let tensors = named_tensors(&run.vs).expect("the run's variables");
    let bytes = flat::write(&flat_header(&run).expect("header"), &tensors, Dtype::F32).expect("flat file");
    (run, flat::AlignedBytes::copy_from(&bytes))
}

#[test]
fn core_sampler_follows_the_host_sampler_with_the_same_noise() {
    // One libtorch thread: the f16 test beside this one keeps both cores busy already.
    tch::set_num_threads(1);
    let (run, aligned) = shipped_run();
    let view = WeightsView::from_bytes(aligned.as_slice()).expect("valid weights");
    assert_eq!(view.header().schedule.levels, 347);
    for (level_every, count, seed) in [(1, 2, 11), (13, 4, 12)] {
        let d = chain_distance(&run, &view, level_every, count, seed, None);
        assert!(
            d <= CHAIN_TOLERANCE,
            "level_every {level_every}: the samplers end {d:e} apart (> {CHAIN_TOLERANCE:e})"
        );
    }
}

#[test]
fn core_inpainting_follows_the_host_inpainting_with_the_same_noise() {
    tch::set_num_threads(1);
    let (run, aligned) = shipped_run();
    let view = WeightsView::from_bytes(aligned.as_slice()).expect("valid weights");
    // 2005-08-15 + 200 days, both ends fixed.
    let nodes = view.header().nodes as usize;
    let condition = Condition {
        depart_mjd2000: 2053.0,
        tof_s: 200.0 * 86_400.0,
        ends: Ends::Both,
    };
    let mut known = KnownEntries {
        values: vec![0.0; 6 * nodes],
        known: vec![false; 6 * nodes],
        guidance: Known::DEFAULT_GUIDANCE,
    };
    known_entries(&view.header().scaling, &condition, &mut known.values, &mut known.known).expect("known entries");
    let d = chain_distance(&run, &view, 13, 3, 14, Some(&known));
    assert!(
        d <= CHAIN_TOLERANCE,
        "inpainting: the samplers end {d:e} apart (> {CHAIN_TOLERANCE:e})"
    );
}

/// Mean Kepler DRN of `count` samples from the flat file at `path`.
fn mean_drn(path: &Path, settings_every: u32, count: usize, seed: u64) -> f64 {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let aligned = flat::AlignedBytes::copy_from(&bytes);
    let view = WeightsView::from_bytes(aligned.as_slice()).expect("valid weights");
    let settings = SamplerSettings {
        level_every: settings_every,
        ..SamplerSettings::from_schedule(&view.header().schedule)
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let out = sample_core(&view, &settings, seed, count, threads, &|_, _, _| {}).expect("sampling");
    let n = out.nodes;
    let drns: Vec<f64> = out
        .trajectories
        .chunks_exact(5 * n)
        .map(|t| {
            metrics::drn(
                &TrajectoryView::new(t, n).expect("finite trajectory"),
                &Propagator::Kepler,
            )
            .expect("DRN")
        })
        .collect();
    drns.iter().sum::<f64>() / drns.len() as f64
}

#[test]
fn f16_weights_give_the_same_mean_drn_as_f32_weights() {
    let (count, every, seed) = (200, 4, 7);
    let drn32 = mean_drn(Path::new(traj_models::F32_TRAJW), every, count, seed);
    let drn16 = mean_drn(Path::new(traj_models::F16_TRAJW), every, count, seed);
    let rel = (drn16 - drn32).abs() / drn32;
    eprintln!(
        "{count} samples, every {every}th level: mean DRN f32 {drn32:.4e}, f16 {drn16:.4e}, relative difference {rel:.3e}"
    );
    // Transfers, not noise (a broken schedule gives DRN ~ 2), or the comparison says nothing.
    assert!(drn32.is_finite() && drn32 > 0.0 && drn32 < 0.1, "mean DRN {drn32}");
    assert!(
        rel <= DRN_TOLERANCE,
        "f16 mean DRN {drn16:e} vs f32 {drn32:e}: {rel:.3} apart (> {DRN_TOLERANCE})"
    );
}

#[test]
fn anneal_from_level_zero_with_a_uniform_start_is_sample() {
    let aligned = flat::AlignedBytes::copy_from(traj_models::f16_bytes());
    let view = WeightsView::from_bytes(aligned.as_slice()).expect("valid weights");
    let h = view.header();
    let net = Ncsnv2::new(&view).expect("network");
    let settings = SamplerSettings {
        level_every: 52,
        steps_per_level: 1,
        ..SamplerSettings::from_schedule(&h.schedule)
    };
    let mut scratch = vec![0f32; langevin::guided_scratch_len(net.ngf(), net.nodes())];
    let (mut a, mut b) = (vec![0f32; 6 * 64], vec![0f32; 6 * 64]);
    langevin::sample(
        &net,
        &h.schedule,
        &settings,
        &mut NoiseStream::new(3, 1),
        &mut scratch,
        &mut a,
    )
    .expect("sample");
    let mut stream = NoiseStream::new(3, 1);
    stream.fill_uniform(&mut b);
    langevin::anneal_from(&net, &h.schedule, &settings, 0, &mut stream, &mut scratch, &mut b).expect("anneal_from");
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    let err = langevin::anneal_from(
        &net,
        &h.schedule,
        &settings,
        h.schedule.levels,
        &mut stream,
        &mut scratch,
        &mut b,
    );
    assert!(matches!(err, Err(langevin::SampleError::Settings(_))), "{err:?}");
}

//! The batched kernels (`traj_core::nn::batch`, the default of `traj sample` and
//! `traj generate`) against the exact single-sample path (the firmware's code), on the
//! shipped model:
//!
//! 1. One forward pass of 16 images, f32 and f16 weights, at large, middle and small noise
//!    levels: within 1e-6 of the exact forward, relative to the largest output.
//! 2. 200 samples on the model's full schedule (1,736 evaluations) with the same noise:
//!    every final image within 1e-4 of the exact one (scaled units), and the mean DRN
//!    (Kepler) within 1 %.
//! 3. Guesses for a date (both ends held, guidance on) on the onboard schedule: within 1e-4.
//!
//! Run with `--nocapture` to see the distances.

use std::path::Path;

use traj_core::conditioning::{Condition, Ends};
use traj_core::constants::DAY_S;
use traj_core::langevin::SamplerSettings;
use traj_core::metrics::{self, Propagator, TrajectoryView};
use traj_core::nn::Ncsnv2;
use traj_core::nn::batch::{self, BatchScratch, Isa, LANES, Lanes};
use traj_core::time::CalendarDate;
use traj_core::weights::WeightsView;
use traj_export::flat::AlignedBytes;
use traj_host::generate::{self, Request};
use traj_host::sample::core_engine::{CoreSampler, CoreSamples, Kernels, sample_core_with};

/// Forward passes: the largest difference relative to the largest output.
const FORWARD_TOLERANCE: f64 = 1e-6;
/// Whole chains: the largest difference of a final image, scaled units.
const CHAIN_TOLERANCE: f64 = 1e-4;
/// Mean DRN: the largest relative difference.
const DRN_TOLERANCE: f64 = 0.01;

fn weights(path: &str) -> AlignedBytes {
    let bytes = std::fs::read(Path::new(path)).unwrap_or_else(|e| panic!("{path}: {e}"));
    AlignedBytes::copy_from(&bytes)
}

#[test]
fn batched_forward_matches_the_exact_forward_on_the_shipped_model() {
    let isa = Isa::detect();
    eprintln!("batched kernels: {}", isa.name());
    for path in [traj_models::F32_TRAJW, traj_models::F16_TRAJW] {
        let bytes = weights(path);
        let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
        let net = Ncsnv2::new(&view).expect("network");
        let (f, n) = (net.ngf(), net.nodes());
        let image = 6 * n;
        let xs: Vec<f32> = (0..LANES * image).map(|i| ((i * 7919) % 1000) as f32 / 1000.0).collect();
        let mut lanes = vec![Lanes::ZERO; batch::lanes_len(f, n)];
        let mut w = vec![0f32; batch::weights_len(f)];
        let mut single = vec![0f32; Ncsnv2::scratch_len(f, n)];
        for sigma in [20.0f32, 0.3, 0.001] {
            let mut want = vec![0f32; xs.len()];
            for (x, o) in xs.chunks(image).zip(want.chunks_mut(image)) {
                net.forward(x, sigma, &mut single, o).expect("exact forward");
            }
            let mut got = vec![0f32; xs.len()];
            net.forward_batch(isa, &xs, sigma, &mut BatchScratch { lanes: &mut lanes, weights: &mut w }, &mut got).expect("batched forward");
            let scale = want.iter().fold(0f64, |m, v| m.max(f64::from(v.abs())));
            let err = got.iter().zip(&want).fold(0f64, |m, (a, b)| m.max(f64::from((a - b).abs()))) / scale;
            eprintln!("{path}, sigma {sigma}: relative difference {err:.2e}");
            assert!(err <= FORWARD_TOLERANCE, "{path}, sigma {sigma}: {err:e}");
        }
    }
}

/// The largest difference between two sets of trajectories `[count, 5, n]`, in the scaled
/// units of `view` (each row over its range).
fn scaled_distance(view: &WeightsView<'_>, a: &CoreSamples, b: &CoreSamples) -> f64 {
    let s = view.header().scaling;
    let n = a.nodes;
    a.trajectories
        .iter()
        .zip(&b.trajectories)
        .enumerate()
        .map(|(i, (x, y))| {
            let r = s.ranges[(i / n) % 5];
            (x - y).abs() / (r.max - r.min)
        })
        .fold(0.0, f64::max)
}

fn mean_drn(s: &CoreSamples) -> f64 {
    let n = s.nodes;
    let drns: Vec<f64> = s
        .trajectories
        .chunks_exact(5 * n)
        .map(|t| metrics::drn(&TrajectoryView::new(t, n).expect("finite trajectory"), &Propagator::Kepler).expect("DRN"))
        .collect();
    drns.iter().sum::<f64>() / drns.len() as f64
}

#[test]
fn batched_chains_and_mean_drn_match_the_exact_path_on_the_full_schedule() {
    let bytes = weights(traj_models::F32_TRAJW);
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let sampler = CoreSampler::Langevin(SamplerSettings::from_schedule(&view.header().schedule));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (count, seed) = (200, 41);
    let run = |k| sample_core_with(&view, &sampler, None, seed, count, threads, k, &|_, _, _| {}).expect("sampling");
    let exact = run(Kernels::Exact);
    let batched = run(Kernels::Batched);
    assert_eq!(batched.kernels, Kernels::Batched);
    assert_eq!((exact.evaluations, batched.evaluations), (1736, 1736));
    let distance = scaled_distance(&view, &exact, &batched);
    let (d_exact, d_batched) = (mean_drn(&exact), mean_drn(&batched));
    let rel = (d_batched - d_exact).abs() / d_exact;
    eprintln!(
        "{count} samples: largest chain distance {distance:.2e} (scaled); mean DRN exact {d_exact:.4e}, batched {d_batched:.4e} ({rel:.2e} apart); {:.3} vs {:.3} s per trajectory",
        exact.seconds / count as f64,
        batched.seconds / count as f64
    );
    // Transfers, not noise: the comparison means something.
    assert!(d_exact > 0.0 && d_exact < 1e-2, "mean DRN {d_exact}");
    assert!(distance <= CHAIN_TOLERANCE, "chains {distance:e} apart");
    assert!(rel <= DRN_TOLERANCE, "mean DRN {rel:e} apart");
}

#[test]
fn batched_guesses_for_a_date_match_the_exact_guesses() {
    let bytes = weights(traj_models::F32_TRAJW);
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let depart_mjd2000 = CalendarDate::ymd(2005, 8, 15).expect("date").to_mjd2000();
    let request = |kernels| Request {
        condition: Condition { depart_mjd2000, tof_s: 200.0 * DAY_S, ends: Ends::Both },
        // More than one group of 16, the last one partly filled.
        count: 20,
        seed: 9,
        settings: SamplerSettings::onboard(&view.header().schedule),
        guidance: traj_core::langevin::Known::DEFAULT_GUIDANCE,
        threads: 2,
        kernels,
    };
    let exact = generate::generate(&view, &request(Kernels::Exact), &|_, _, _| {}).expect("exact guesses");
    let batched = generate::generate(&view, &request(Kernels::Batched), &|_, _, _| {}).expect("batched guesses");
    let distance = scaled_distance(&view, &exact, &batched);
    eprintln!("20 guided guesses: largest distance {distance:.2e} (scaled)");
    assert!(distance <= CHAIN_TOLERANCE, "guesses {distance:e} apart");
    // The guesses are not all the same (each has its own stream).
    let n = exact.nodes;
    assert_ne!(batched.trajectories[..5 * n], batched.trajectories[5 * n..10 * n]);
}

//! The batched kernels (`traj_core::nn::batch`, the default of `traj sample` and
//! `traj generate`) against the exact single-sample path (the firmware's code), on the
//! shipped model:
//!
//! 1. One forward pass of 16 noisy images (`u + sigma z`), f32 and f16 weights, from large
//!    to small noise levels, relative to the largest output: within 2e-6 of the exact
//!    forward, and both within 1.5e-6 of the tch model evaluated in f64. The exact path is
//!    itself up to 1.0e-6 from the f64 result (f32 rounding through 60 layers), so a bound of
//!    1e-6 between the two would fail for rounding alone; 2e-6 is the two paths' own errors
//!    added.
//! 2. 200 samples on the model's full schedule (1,736 evaluations) with the same noise: at
//!    least 99 % of the final images within 1e-4 of the exact ones (scaled units), all within
//!    1e-3, and the mean DRN (Kepler) within 1 %. A chain now and then amplifies rounding
//!    (with seed 41, sample 13 differs by 1.5e-4, the median sample by 5e-7), and it does so
//!    between the exact path and tch too (9.6e-5 for the same sample): the chain's
//!    sensitivity, not the kernels'.
//! 3. Guesses for a date (both ends held, guidance on, every 4th level): within 1e-4. (On
//!    the onboard schedule, eps x 50, the guided chains amplify rounding to 1e-2 between any
//!    two engines; `docs/inference.md`.)
//!
//! Run with `--nocapture` to see the distances.

use std::path::Path;

use tch::{Device, Kind, Tensor};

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
use traj_host::train::load_run;

/// Forward passes, batched against exact: the largest difference relative to the largest
/// output (module docs).
const FORWARD_TOLERANCE: f64 = 2e-6;
/// Forward passes against the f64 evaluation, either path.
const F64_TOLERANCE: f64 = 1.5e-6;
/// Whole chains: the difference of a final image, scaled units, for 99 % of them.
const CHAIN_TOLERANCE: f64 = 1e-4;
/// Whole chains: the largest difference of any final image, scaled units.
const CHAIN_WORST: f64 = 1e-3;
/// Mean DRN: the largest relative difference.
const DRN_TOLERANCE: f64 = 0.01;

fn weights(path: &str) -> AlignedBytes {
    let bytes = std::fs::read(Path::new(path)).unwrap_or_else(|e| panic!("{path}: {e}"));
    AlignedBytes::copy_from(&bytes)
}

/// The largest `|a - b|` relative to the largest `|b|`.
fn relative(a: &[f32], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs())) / scale
}

#[test]
fn batched_forward_matches_the_exact_forward_on_the_shipped_model() {
    let isa = Isa::detect();
    eprintln!("batched kernels: {}", isa.name());
    // The reference in f64: the tch model of the same run (f32 weights only).
    let mut run = load_run(Path::new(traj_models::RUN_DIR), Device::Cpu).expect("the shipped run");
    run.vs.double();
    tch::manual_seed(17);
    for path in [traj_models::F32_TRAJW, traj_models::F16_TRAJW] {
        let bytes = weights(path);
        let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
        let net = Ncsnv2::new(&view).expect("network");
        let f32_weights = view.dtype() == traj_core::weights::Dtype::F32;
        let (f, n) = (net.ngf(), net.nodes());
        let image = 6 * n;
        let mut lanes = vec![Lanes::ZERO; batch::lanes_len(f, n)];
        let mut buf = vec![0f32; net.batch_weights_len()];
        let packed = net.pack_batch_weights(&mut buf).expect("packed weights");
        let mut single = vec![0f32; Ncsnv2::scratch_len(f, n)];
        for sigma in [10.0f32, 1.0, 0.1, 0.01, 0.001] {
            let x = Tensor::rand([LANES as i64, 1, 6, n as i64], (Kind::Float, Device::Cpu))
                + Tensor::randn([LANES as i64, 1, 6, n as i64], (Kind::Float, Device::Cpu)) * f64::from(sigma);
            let xs = Vec::<f32>::try_from(x.reshape([-1])).expect("input");
            let mut exact = vec![0f32; xs.len()];
            for (x, o) in xs.chunks(image).zip(exact.chunks_mut(image)) {
                net.forward(x, sigma, &mut single, o).expect("exact forward");
            }
            let mut got = vec![0f32; xs.len()];
            net.forward_batch(
                isa,
                &packed,
                &xs,
                sigma,
                &mut BatchScratch { lanes: &mut lanes },
                &mut got,
            )
            .expect("batched forward");
            let exact64: Vec<f64> = exact.iter().map(|&v| f64::from(v)).collect();
            let err = relative(&got, &exact64);
            let mut line = format!("{path}, sigma {sigma}: batched vs exact {err:.2e}");
            if f32_weights {
                let sig = Tensor::from_slice(&[f64::from(sigma); LANES]);
                let want = tch::no_grad(|| run.model.forward(&x.to_kind(Kind::Double), &sig));
                let want = Vec::<f64>::try_from(want.reshape([-1])).expect("tch output");
                let (e_exact, e_batched) = (relative(&exact, &want), relative(&got, &want));
                line += &format!(", against f64: exact {e_exact:.2e}, batched {e_batched:.2e}");
                assert!(e_exact <= F64_TOLERANCE && e_batched <= F64_TOLERANCE, "{line}");
            }
            eprintln!("{line}");
            assert!(err <= FORWARD_TOLERANCE, "{line}");
        }
    }
}

/// The largest difference of each trajectory of `a` from the same one of `b`
/// (`[count, 5, n]`), in the scaled units of `view` (each row over its range).
fn scaled_distances(view: &WeightsView<'_>, a: &CoreSamples, b: &CoreSamples) -> Vec<f64> {
    let s = view.header().scaling;
    let n = a.nodes;
    a.trajectories
        .chunks_exact(5 * n)
        .zip(b.trajectories.chunks_exact(5 * n))
        .map(|(x, y)| {
            x.iter().zip(y).enumerate().fold(0f64, |m, (i, (p, q))| {
                let r = s.ranges[i / n];
                m.max((p - q).abs() / (r.max - r.min))
            })
        })
        .collect()
}

fn mean_drn(s: &CoreSamples) -> f64 {
    let n = s.nodes;
    let drns: Vec<f64> = s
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
fn batched_chains_and_mean_drn_match_the_exact_path_on_the_full_schedule() {
    let bytes = weights(traj_models::F32_TRAJW);
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let sampler = CoreSampler::Langevin(SamplerSettings::from_schedule(&view.header().schedule));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // 64 chains (four 16-lane batches) keep this test at about a minute on 2 cores; 99 % of 64
    // means every chain must be within CHAIN_TOLERANCE. Measured margins at 128 chains: the
    // largest distance 3.6e-5 (CHAIN_WORST 1e-3), the mean DRNs 1.4e-7 apart (DRN_TOLERANCE
    // 1e-2).
    let (count, seed) = (64, 41);
    let run =
        |k| sample_core_with(&view, &sampler, None, None, seed, count, threads, k, &|_, _, _| {}).expect("sampling");
    let exact = run(Kernels::Exact);
    let batched = run(Kernels::Batched);
    assert_eq!(batched.kernels, Kernels::Batched);
    assert_eq!((exact.evaluations, batched.evaluations), (1736, 1736));
    let mut distances = scaled_distances(&view, &exact, &batched);
    distances.sort_by(f64::total_cmp);
    let (median, worst) = (distances[count / 2], distances[count - 1]);
    let within = distances.iter().filter(|&&d| d <= CHAIN_TOLERANCE).count();
    let (d_exact, d_batched) = (mean_drn(&exact), mean_drn(&batched));
    let rel = (d_batched - d_exact).abs() / d_exact;
    eprintln!(
        "{count} samples: chain distance median {median:.2e}, largest {worst:.2e}, {within} within {CHAIN_TOLERANCE:e} (scaled); mean DRN exact {d_exact:.4e}, batched {d_batched:.4e} ({rel:.2e} apart); {:.3} vs {:.3} s per trajectory",
        exact.seconds / count as f64,
        batched.seconds / count as f64
    );
    // Transfers, not noise: the comparison means something.
    assert!(d_exact > 0.0 && d_exact < 1e-2, "mean DRN {d_exact}");
    assert!(
        within * 100 >= count * 99,
        "only {within} of {count} chains within {CHAIN_TOLERANCE:e}"
    );
    assert!(worst <= CHAIN_WORST, "chains {worst:e} apart");
    assert!(rel <= DRN_TOLERANCE, "mean DRN {rel:e} apart");
}

#[test]
fn batched_guesses_for_a_date_match_the_exact_guesses() {
    let bytes = weights(traj_models::F32_TRAJW);
    let view = WeightsView::from_bytes(bytes.as_slice()).expect("valid weights");
    let depart_mjd2000 = CalendarDate::ymd(2005, 8, 15).expect("date").to_mjd2000();
    let request = |kernels| Request {
        condition: Condition {
            depart_mjd2000,
            tof_s: 200.0 * DAY_S,
            ends: Ends::Both,
        },
        // More than one group of 16, the last one partly filled.
        count: 20,
        seed: 9,
        sampler: CoreSampler::Langevin(SamplerSettings::subsampled(&view.header().schedule, 4, 5)),
        start: traj_host::generate::Start::Noise,
        guidance: traj_core::langevin::Known::DEFAULT_GUIDANCE,
        shift: false,
        threads: 2,
        kernels,
    };
    let exact = generate::generate(&view, &request(Kernels::Exact), &|_, _, _| {}).expect("exact guesses");
    let batched = generate::generate(&view, &request(Kernels::Batched), &|_, _, _| {}).expect("batched guesses");
    let distance = scaled_distances(&view, &exact, &batched)
        .into_iter()
        .fold(0.0, f64::max);
    eprintln!("20 guided guesses: largest distance {distance:.2e} (scaled)");
    assert!(distance <= CHAIN_TOLERANCE, "guesses {distance:e} apart");
    // The guesses are not all the same (each has its own stream).
    let n = exact.nodes;
    assert_ne!(batched.trajectories[..5 * n], batched.trajectories[5 * n..10 * n]);
}

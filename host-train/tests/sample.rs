//! The annealed Langevin sampler (`traj_host::sample`) on an analytic score, its noise
//! sources, and the network wrapper.
//!
//! Key test: data ~ N(mu, s^2) independently per pixel; the noised density is
//! N(mu, s^2 + sigma^2), whose score is -(x - mu) / (s^2 + sigma^2). The chain is then linear
//! and Gaussian, so its mean and variance follow an exact recursion from x0 ~ U[0, 1)
//! (mean 1/2, variance 1/12): with c = s^2 + sigma_i^2 and a = alpha_i,
//! m' = mu + (1 - a/c)(m - mu), v' = (1 - a/c)^2 v + 2a, and the denoising step multiplies
//! the deviation by 1 - sigma_L^2 / (s^2 + sigma_L^2). The sample moments must match that
//! recursion within 5 standard errors, and the recursion must land near (mu, s).

use std::sync::Mutex;

use tch::{Device, Kind, Tensor, nn};
use traj_host::dataset::{Range, Scaling};
use traj_host::model::{ModelConfig, Ncsnv2};
use traj_host::sample::noise::{PortableStream, ln_f64, stream_state};
use traj_host::sample::{
    self, GenerateOptions, Levels, NoiseKind, NoiseSource, PortableNoise, SampleError, SamplerConfig, SnapshotConfig,
    TchNoise,
};
use traj_host::schedule::{LangevinConfig, NoiseSchedule};

/// libtorch's generator is process-wide: tests that seed it or draw from it take this lock.
static TCH_RNG: Mutex<()> = Mutex::new(());

const MU: f64 = 0.5;
const S: f64 = 0.1;

fn gaussian_score(x: &Tensor, sigma: &Tensor) -> Tensor {
    let c = sigma.to_kind(Kind::Float).pow_tensor_scalar(2.0) + S * S;
    -(x - MU) / c.view([-1, 1, 1, 1])
}

fn to_vec(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(&t.to_device(Device::Cpu).contiguous().view([-1])).unwrap()
}

/// Mean and variance of the linear chain (see the module description).
fn predicted_moments(cfg: &SamplerConfig) -> (f64, f64) {
    let sig = &cfg.sigmas;
    let sl = *sig.last().unwrap();
    let (mut m, mut v) = (0.5, 1.0 / 12.0);
    for i in cfg.visited_levels().unwrap() {
        let c = S * S + sig[i] * sig[i];
        let a = cfg.langevin.eps * sig[i] * sig[i] / (sl * sl);
        for _ in 0..cfg.langevin.steps_per_level {
            m = MU + (1.0 - a / c) * (m - MU);
            v = (1.0 - a / c).powi(2) * v + 2.0 * a;
        }
    }
    if cfg.langevin.denoise {
        let k = 1.0 - sl * sl / (S * S + sl * sl);
        m = MU + k * (m - MU);
        v *= k * k;
    }
    (m, v)
}

fn moments(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var)
}

/// Runs the paper's 16-node schedule (234 levels, T = 5, eps 1.00098684e-5, denoising) on
/// 256 x [1, 6, 16] and checks moments and the evaluation count.
fn check_gaussian_target(noise: &mut dyn NoiseSource, what: &str) {
    let cfg = SamplerConfig::new(&NoiseSchedule::paper(16), LangevinConfig::default());
    let mut calls = 0usize;
    let mut score = |x: &Tensor, s: &Tensor| {
        calls += 1;
        gaussian_score(x, s)
    };
    let out = sample::annealed_langevin(&mut score, 256, 16, Device::Cpu, &cfg, noise).unwrap();
    assert_eq!(calls, LangevinConfig::default().evaluations(234));
    assert_eq!(calls, 1171);
    assert_eq!(out.evaluations, calls);
    assert_eq!(out.x.size(), [256, 1, 6, 16]);
    let x = to_vec(&out.x);
    let (m, v) = moments(&x);
    let (pm, pv) = predicted_moments(&cfg);
    let n = x.len() as f64; // 24,576 independent pixels
    let se_m = (pv / n).sqrt();
    let se_v = pv * (2.0 / (n - 1.0)).sqrt();
    eprintln!(
        "{what}: mean {m:.5} (predicted {pm:.5}, se {se_m:.1e}), std {:.5} (predicted {:.5}); target ({MU}, {S})",
        v.sqrt(),
        pv.sqrt()
    );
    assert!((m - pm).abs() < 5.0 * se_m, "{what}: mean {m} vs {pm}");
    assert!((v - pv).abs() < 5.0 * se_v, "{what}: variance {v} vs {pv}");
    // The schedule itself lands near the data distribution: mean within 1e-3, std within 3 %.
    assert!(
        (pm - MU).abs() < 1e-3 && (pv.sqrt() / S - 1.0).abs() < 0.03,
        "predicted ({pm}, {})",
        pv.sqrt()
    );
    assert!(x.iter().all(|&v| (0.0..=1.0).contains(&v)));
}

#[test]
fn gaussian_target_portable_noise() {
    check_gaussian_target(&mut PortableNoise::new(2019, 0, Device::Cpu), "portable");
}

#[test]
fn gaussian_target_tch_noise() {
    let _lock = TCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
    check_gaussian_target(&mut TchNoise::new(2019, Device::Cpu), "tch");
}

/// A short schedule for the cheaper tests.
fn short_cfg() -> SamplerConfig {
    let mut cfg = SamplerConfig::new(
        &NoiseSchedule {
            sigma_max: 2.0,
            sigma_min: 0.01,
            levels: 40,
        },
        LangevinConfig {
            steps_per_level: 3,
            ..LangevinConfig::default()
        },
    );
    cfg.levels = Levels::Every(3);
    cfg
}

fn run_short(noise: &mut dyn NoiseSource, batch: i64) -> Tensor {
    sample::annealed_langevin(&mut gaussian_score, batch, 16, Device::Cpu, &short_cfg(), noise)
        .unwrap()
        .x
}

#[test]
fn fixed_seed_is_bitwise_reproducible_portable() {
    let a = to_vec(&run_short(&mut PortableNoise::new(5, 0, Device::Cpu), 8));
    let b = to_vec(&run_short(&mut PortableNoise::new(5, 0, Device::Cpu), 8));
    let c = to_vec(&run_short(&mut PortableNoise::new(6, 0, Device::Cpu), 8));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.iter().zip(&c).filter(|(x, y)| x != y).count() > a.len() * 9 / 10);
}

#[test]
fn fixed_seed_is_bitwise_reproducible_tch() {
    let _lock = TCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let a = to_vec(&run_short(&mut TchNoise::new(5, Device::Cpu), 8));
    let b = to_vec(&run_short(&mut TchNoise::new(5, Device::Cpu), 8));
    let c = to_vec(&run_short(&mut TchNoise::new(6, Device::Cpu), 8));
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.iter().zip(&c).filter(|(x, y)| x != y).count() > a.len() * 9 / 10);
}

/// Portable noise: sample j sees stream j whatever the batching, so a batch of 6 equals
/// batches of 4 and 2 (the analytic score is elementwise).
#[test]
fn portable_noise_is_batch_independent() {
    let all = to_vec(&run_short(&mut PortableNoise::new(9, 0, Device::Cpu), 6));
    let mut parts = to_vec(&run_short(&mut PortableNoise::new(9, 0, Device::Cpu), 4));
    parts.extend(to_vec(&run_short(&mut PortableNoise::new(9, 4, Device::Cpu), 2)));
    let worst = all.iter().zip(&parts).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(worst <= 1e-6, "batch 6 vs 4 + 2 differ by {worst}");
}

#[test]
fn evaluation_count_follows_the_chosen_levels() {
    let cfg = short_cfg(); // 40 levels, every 3rd plus the last: 0, 3, ..., 39 = 14 levels
    assert_eq!(cfg.visited_levels().unwrap(), (0..40).step_by(3).collect::<Vec<_>>());
    for (levels, denoise, want_levels) in [
        (Levels::All, true, 40),
        (Levels::Every(3), false, 14),
        (Levels::Every(7), true, 7), // 0, 7, ..., 35, then 39
        (Levels::Indices(vec![0, 10, 39]), true, 3),
    ] {
        let mut c = cfg.clone();
        c.levels = levels.clone();
        c.langevin.denoise = denoise;
        let mut calls = 0;
        let out = sample::annealed_langevin(
            &mut |x, s| {
                calls += 1;
                gaussian_score(x, s)
            },
            2,
            16,
            Device::Cpu,
            &c,
            &mut PortableNoise::new(1, 0, Device::Cpu),
        )
        .unwrap();
        let want = c.langevin.evaluations(want_levels);
        assert_eq!(
            (calls, out.evaluations, c.evaluations().unwrap()),
            (want, want, want),
            "{levels:?}"
        );
    }
    for bad in [Levels::Every(0), Levels::Indices(vec![3, 3]), Levels::Indices(vec![40])] {
        let mut c = cfg.clone();
        c.levels = bad;
        assert!(matches!(c.visited_levels(), Err(SampleError::Config(_))));
    }
}

/// The sigma passed to the score is the level's, and the step size uses sigma_L of the full
/// schedule even when the last level is skipped: one step from x = mu + 1 with a constant
/// score of 1 and zero noise moves x by exactly alpha.
#[test]
fn step_size_uses_the_full_schedules_smallest_sigma() {
    struct Zero;
    impl NoiseSource for Zero {
        fn uniform(&mut self, shape: &[i64]) -> Tensor {
            Tensor::zeros(shape, (Kind::Float, Device::Cpu))
        }
        fn gaussian(&mut self, shape: &[i64]) -> Tensor {
            Tensor::zeros(shape, (Kind::Float, Device::Cpu))
        }
    }
    let mut cfg = SamplerConfig::new(
        &NoiseSchedule {
            sigma_max: 1.0,
            sigma_min: 0.1,
            levels: 3,
        },
        LangevinConfig {
            steps_per_level: 1,
            eps: 1e-3,
            denoise: false,
        },
    );
    cfg.levels = Levels::Indices(vec![1]);
    let mut seen = Vec::new();
    let out = sample::annealed_langevin(
        &mut |x, s| {
            seen.push(to_vec(s));
            Tensor::ones_like(x)
        },
        2,
        4,
        Device::Cpu,
        &cfg,
        &mut Zero,
    )
    .unwrap();
    let sigma1 = cfg.sigmas[1]; // sqrt(0.1)
    assert_eq!(seen, vec![vec![sigma1 as f32; 2]]);
    let alpha = 1e-3 * sigma1 * sigma1 / (0.1 * 0.1); // 0.01
    for v in to_vec(&out.x) {
        assert!((v as f64 - alpha).abs() < 1e-7, "{v} vs {alpha}");
    }
}

#[test]
fn non_finite_values_name_the_level_and_step() {
    let cfg = short_cfg(); // visits 0, 3, 6, ...: the 8th call is level 6, step 1
    let mut calls = 0;
    let err = sample::annealed_langevin(
        &mut |x, s| {
            calls += 1;
            if calls == 8 { x * f64::NAN } else { gaussian_score(x, s) }
        },
        4,
        16,
        Device::Cpu,
        &cfg,
        &mut PortableNoise::new(1, 0, Device::Cpu),
    )
    .unwrap_err();
    assert_eq!(
        err,
        SampleError::NonFinite {
            level: 6,
            sigma: cfg.sigmas[6],
            step: Some(1)
        }
    );
    assert!(
        err.to_string().contains("noise level 6") && err.to_string().contains("step 1"),
        "{err}"
    );

    // Infinity in the denoising step.
    let total = cfg.evaluations().unwrap();
    let mut calls = 0;
    let err = sample::annealed_langevin(
        &mut |x, s| {
            calls += 1;
            if calls == total {
                Tensor::full_like(x, f64::INFINITY)
            } else {
                gaussian_score(x, s)
            }
        },
        4,
        16,
        Device::Cpu,
        &cfg,
        &mut PortableNoise::new(1, 0, Device::Cpu),
    )
    .unwrap_err();
    assert_eq!(
        err,
        SampleError::NonFinite {
            level: 39,
            sigma: cfg.sigmas[39],
            step: None
        }
    );
    assert!(err.to_string().contains("denoising"), "{err}");
}

#[test]
fn snapshots_of_one_sample() {
    let mut cfg = short_cfg(); // 14 visited levels
    cfg.snapshots = Some(SnapshotConfig { sample: 2, every: 4 });
    // x0, after visited levels 4, 8, 12, after the last (14), the output: 5 + 1.
    assert_eq!(cfg.snapshot_count().unwrap(), 6);
    let mut noise = PortableNoise::new(3, 0, Device::Cpu);
    let out = sample::annealed_langevin(&mut gaussian_score, 4, 16, Device::Cpu, &cfg, &mut noise).unwrap();
    let snaps = out.snapshots.unwrap();
    assert_eq!(snaps.size(), [6, 1, 6, 16]);
    // The first is sample 2's x0 (its own stream), the last its output.
    let mut x0 = vec![0f32; 96];
    PortableStream::new(3, 2).fill_uniform(&mut x0);
    assert_eq!(to_vec(&snaps.get(0)), x0);
    assert_eq!(to_vec(&snaps.get(5)), to_vec(&out.x.get(2)));
    // Early snapshots are noisy, the later ones close to the output.
    let spread = |t: &Tensor| f64::try_from(t.std(true)).unwrap();
    assert!(spread(&snaps.get(1)) > spread(&snaps.get(5)) * 2.0);

    cfg.snapshots = Some(SnapshotConfig { sample: 4, every: 1 });
    let err = sample::annealed_langevin(&mut gaussian_score, 4, 16, Device::Cpu, &cfg, &mut noise).unwrap_err();
    assert!(matches!(err, SampleError::Config(_)));
}

fn stats(v: &[f32]) -> (f64, f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n;
    let m4 = v.iter().map(|&x| (x as f64 - m).powi(4)).sum::<f64>() / n;
    (m, var, m4 / (var * var))
}

/// Moments of 2^20 values: uniform mean 1/2 (se 2.8e-4), variance 1/12 (se 7.4e-5);
/// Gaussian mean 0 (se 1e-3), variance 1 (se 1.4e-3), kurtosis 3 (se 4.8e-3); 5 se each.
fn check_moments(noise: &mut dyn NoiseSource, what: &str) {
    let shape = [64, 1, 128, 128];
    let u = noise.uniform(&shape);
    assert_eq!((u.size(), u.kind()), (shape.to_vec(), Kind::Float));
    let u = to_vec(&u);
    let (m, v, _) = stats(&u);
    assert!(
        (m - 0.5).abs() < 1.5e-3 && (v - 1.0 / 12.0).abs() < 4e-4,
        "{what} uniform: {m} {v}"
    );
    assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
    let g = to_vec(&noise.gaussian(&shape));
    let (m, v, k) = stats(&g);
    eprintln!("{what}: gaussian mean {m:.2e} variance {v:.5} kurtosis {k:.4}");
    assert!(
        m.abs() < 5e-3 && (v - 1.0).abs() < 7e-3 && (k - 3.0).abs() < 2.4e-2,
        "{what} gaussian: {m} {v} {k}"
    );
    // Two draws differ.
    assert_ne!(g, to_vec(&noise.gaussian(&shape)));
}

#[test]
fn portable_noise_moments() {
    check_moments(&mut PortableNoise::new(11, 0, Device::Cpu), "portable");
}

#[test]
fn tch_noise_moments() {
    let _lock = TCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
    check_moments(&mut TchNoise::new(11, Device::Cpu), "tch");
}

/// Test vectors for other implementations of the portable stream (seed 0, sample 0 and
/// seed 2019, sample 3), and the transform checked against std's `ln` and `sqrt`.
#[test]
fn portable_stream_test_vectors() {
    assert_eq!(stream_state(0, 0), 0xE220_A839_7B1D_CDAF); // SplitMix64(0)'s first output
    let mut s = PortableStream::new(0, 0);
    let u: Vec<f32> = (0..4).map(|_| s.uniform()).collect();
    let g: Vec<f32> = {
        let mut g = vec![0f32; 4];
        s.fill_gaussian(&mut g);
        g
    };
    eprintln!("seed 0 sample 0: uniform {u:?} gaussian {g:?}");
    let mut s3 = PortableStream::new(2019, 3);
    let mut g3 = vec![0f32; 3];
    s3.fill_gaussian(&mut g3);
    eprintln!(
        "seed 2019 sample 3: gaussian {g3:?} state {:#018x}",
        stream_state(2019, 3)
    );
    let bits: Vec<u32> = u.iter().chain(&g).chain(&g3).map(|v| v.to_bits()).collect();
    eprintln!("bits {bits:#010x?}");
    assert_eq!(bits, GOLDEN.to_vec());

    // The polar method by hand with std's ln, from the same raw outputs.
    let mut raw = traj_host::dataset::SplitMix64::new(stream_state(0, 0));
    for _ in 0..4 {
        raw.next_u64();
    }
    let mut by_hand = Vec::new();
    while by_hand.len() < 4 {
        let a = 2.0 * ((raw.next_u64() >> 11) as f64 / 9_007_199_254_740_992.0) - 1.0;
        let b = 2.0 * ((raw.next_u64() >> 11) as f64 / 9_007_199_254_740_992.0) - 1.0;
        let q = a * a + b * b;
        if q >= 1.0 || q == 0.0 {
            continue;
        }
        let f = (-2.0 * q.ln() / q).sqrt();
        by_hand.extend([(a * f) as f32, (b * f) as f32]);
    }
    for (x, y) in g.iter().zip(&by_hand) {
        assert!((x - y).abs() <= f32::EPSILON * x.abs().max(1.0), "{x} vs {y}");
    }
    assert!((ln_f64(0.25) - 0.25f64.ln()).abs() < 1e-16);
}

/// Bits of: 4 uniforms then 4 Gaussians of seed 0, sample 0; 3 Gaussians of seed 2019,
/// sample 3 (the last pair's second value dropped). Reproduced independently in Python
/// (`math.log`, `math.sqrt`) from the module documentation of `sample::noise`.
const GOLDEN: [u32; 11] = [
    0x3f2706dd, 0x3f3382a3, 0x3ec63522, 0x3f280aba, // 0.6524485, 0.7012121, 0.38712412, 0.6564137
    0x3ec3e292, 0xbef0acf0, 0x3f5c2677, 0xbf3991ca, // 0.38258797, -0.4700694, 0.8599619, -0.7248808
    0xbfaec68e, 0x3f256a1a, 0x3e455023, // -1.3654344, 0.64615023, 0.19268851
];

/// The wrapper around the network: shape, finiteness and the evaluation count with a tiny
/// randomly initialised model.
#[test]
fn ncsnv2_wrapper_runs() {
    let _lock = TCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = Ncsnv2::new(&vs.root(), &ModelConfig { ngf: 4, nodes: 16 });
    let mut cfg = short_cfg();
    cfg.levels = Levels::Indices(vec![0, 20, 39]);
    let out = sample::sample_ncsnv2(&model, 3, Device::Cpu, &cfg, &mut PortableNoise::new(0, 0, Device::Cpu)).unwrap();
    assert_eq!(out.x.size(), [3, 1, 6, 16]);
    assert_eq!(out.evaluations, cfg.langevin.evaluations(3));
    assert!(to_vec(&out.x).iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
}

/// Batches, unscaling to physical units, snapshots of a sample in the second batch.
#[test]
fn generate_unscales_batches() {
    let r = |min: f64, max: f64| Range { min, max };
    let scaling = Scaling {
        t_max_s: 1000.0,
        ranges: [
            r(0.0, 1000.0),
            r(-2e8, 2e8),
            r(-1e8, 3e8),
            r(-30.0, 30.0),
            r(-20.0, 40.0),
        ],
    };
    let mut cfg = short_cfg();
    cfg.snapshots = Some(SnapshotConfig { sample: 5, every: 5 });
    let opts = GenerateOptions {
        count: 7,
        batch: 3,
        seed: 4,
        noise: NoiseKind::Portable,
        device: Device::Cpu,
    };
    let mut seen = Vec::new();
    let g = sample::generate(&mut gaussian_score, 16, &cfg, &scaling, &opts, &mut |p| {
        seen.push(p.done)
    })
    .unwrap();
    assert_eq!(seen, [3, 6, 7]);
    assert_eq!(g.trajectories.len(), 7 * 5 * 16);
    assert_eq!((g.nodes, g.evaluations), (16, cfg.evaluations().unwrap()));
    assert_eq!(g.snapshot_count, cfg.snapshot_count().unwrap());
    let snaps = g.snapshots.as_ref().unwrap();
    assert_eq!(snaps.len(), g.snapshot_count * 5 * 16);
    // The last snapshot is sample 5's output.
    assert_eq!(&snaps[snaps.len() - 80..], &g.trajectories[5 * 80..6 * 80]);
    for traj in g.trajectories.chunks(80) {
        for (row, range) in scaling.ranges.iter().enumerate() {
            for &v in &traj[row * 16..(row + 1) * 16] {
                assert!(v >= range.min - 1e-6 && v <= range.max + 1e-6, "row {row}: {v}");
            }
        }
        // Mean 0.5 in scaled units: each row's mean near the middle of its range (x near 0 km,
        // y near 1e8 km), within 5 se of a 16-node mean under the short chain's variance.
        let tol = 5.0 * (predicted_moments(&cfg).1 / 16.0).sqrt() * 4e8;
        let mean = |row: usize| traj[row * 16..(row + 1) * 16].iter().sum::<f64>() / 16.0;
        assert!(
            mean(1).abs() < tol && (mean(2) - 1e8).abs() < tol,
            "{} {} (tolerance {tol})",
            mean(1),
            mean(2)
        );
    }
    // Same run in one batch: identical up to f32 rounding (portable noise is per sample).
    let one = sample::generate(
        &mut gaussian_score,
        16,
        &cfg,
        &scaling,
        &GenerateOptions { batch: 7, ..opts },
        &mut |_| {},
    )
    .unwrap();
    let worst = one
        .trajectories
        .iter()
        .zip(&g.trajectories)
        .map(|(a, b)| ((a - b) / 4e8).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "{worst}");

    let bad = GenerateOptions { count: 5, ..opts };
    assert!(matches!(
        sample::generate(&mut gaussian_score, 16, &cfg, &scaling, &bad, &mut |_| {}),
        Err(SampleError::Config(_))
    ));
}

/// `traj sample` end to end on a tiny run (16-node dataset, ngf 2, 2 training steps): output
/// shapes, the JSON report, batch independence with portable noise, and bad arguments.
#[test]
fn cli_sample_end_to_end() {
    use std::process::Command;
    let traj = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_traj"))
            .args(args)
            .output()
            .expect("run traj")
    };
    let dir = std::env::temp_dir().join(format!("traj-sample-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let p = |name: &str| dir.join(name).display().to_string();

    // The core engine draws the portable stream only, and says so before reading anything.
    let out = traj(&[
        "sample",
        "--run",
        &p("nowhere"),
        "--count",
        "1",
        "--out",
        &p("x.npy"),
        "--engine",
        "core",
        "--noise",
        "tch",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("portable"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A missing weight file is a clear error naming it.
    let out = traj(&[
        "sample",
        "--weights",
        &p("missing.trajw"),
        "--count",
        "1",
        "--out",
        &p("x.npy"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("missing.trajw"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A missing run folder is a clear error.
    let out = traj(&["sample", "--run", &p("nowhere"), "--count", "1", "--out", &p("x.npy")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("nowhere"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let ok = |out: std::process::Output| {
        assert!(
            out.status.success(),
            "traj failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    };
    ok(traj(&[
        "dataset",
        "--nodes",
        "16",
        "--out",
        &p("data"),
        "--no-plot",
        "--no-verify",
        "--json",
    ]));
    ok(traj(&[
        "train",
        "--dataset",
        &p("data"),
        "--out",
        &p("run"),
        "--nodes",
        "16",
        "--ngf",
        "2",
        "--steps",
        "2",
        "--batch",
        "4",
        "--device",
        "cpu",
        "--quiet",
        "--json",
    ]));
    let run_dir = p("run");
    let sample = |out: &str, batch: &str, extra: &[&str]| {
        let mut args = vec![
            "sample",
            "--run",
            run_dir.as_str(),
            "--count",
            "5",
            "--seed",
            "7",
            "--out",
            out,
            "--batch",
            batch,
            "--levels-every",
            "60",
            "--steps-per-level",
            "2",
            "--noise",
            "portable",
            "--device",
            "cpu",
            "--json",
        ];
        args.extend_from_slice(extra);
        let out = ok(traj(&args));
        let text = String::from_utf8(out.stdout).unwrap();
        assert_eq!(text.trim().lines().count(), 1);
        serde_json::from_str::<serde_json::Value>(&text).unwrap()
    };
    let report = sample(
        &p("a.npy"),
        "2",
        &["--snapshots", &p("snaps.npy"), "--snapshot-sample", "3"],
    );
    let cfg = traj_host::train::read_run_config(&dir.join("run")).unwrap();
    let levels = Levels::Every(60).resolve(cfg.schedule.levels).unwrap().len();
    let want = LangevinConfig {
        steps_per_level: 2,
        ..cfg.langevin
    }
    .evaluations(levels);
    assert_eq!(report["count"], 5);
    assert_eq!(report["evaluations_per_sample"], want as u64);
    assert!(report["seconds_per_trajectory"].as_f64().unwrap() > 0.0);
    assert_eq!(report["device"], "Cpu");
    let a = traj_host::npy::read_f64(&dir.join("a.npy")).unwrap();
    assert_eq!(a.shape, [5, 5, 16]);
    assert!(a.data.iter().all(|v| v.is_finite()));
    let snaps = traj_host::npy::read_f64(&dir.join("snaps.npy")).unwrap();
    assert_eq!(
        snaps.shape,
        [report["snapshot_count"].as_u64().unwrap() as usize, 5, 16]
    );
    assert_eq!(&snaps.data[snaps.data.len() - 80..], &a.data[3 * 80..4 * 80]);
    // Portable noise: the same samples in one batch of 5 (up to f32 rounding in the network).
    sample(&p("b.npy"), "5", &[]);
    let b = traj_host::npy::read_f64(&dir.join("b.npy")).unwrap();
    let scale: Vec<f64> = {
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("data/meta.json")).unwrap()).unwrap();
        let s = Scaling::from_meta(&meta).unwrap();
        (0..5)
            .map(|r| {
                if r == 0 {
                    s.t_max_s
                } else {
                    s.ranges[r].max - s.ranges[r].min
                }
            })
            .collect()
    };
    let worst = a
        .data
        .iter()
        .zip(&b.data)
        .enumerate()
        .map(|(i, (x, y))| ((x - y) / scale[(i / 16) % 5]).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "batch 2 vs batch 5 differ by {worst} (scaled)");
    let _ = std::fs::remove_dir_all(&dir);
}

//! Few-step samplers on the shipped model, one line each: evaluations, mean and median DRN,
//! samples off the data (DRN above 0.05), scaled dv1 / dv2, Wasserstein distance to the
//! held-out transfers, and with `--refine` the corrector's convergence (boundary (a)).
//!
//! ```text
//! cargo run --release -p traj-host --example few_step -- --count 1000 --seed 7 lang:every=10,T=1 \
//!     edm:steps=20,step=heun,churn=0.6,split=0.002,lchurn=0,smin=0.0003,rho=5,smax=5
//! cargo run --release -p traj-host --example few_step -- --diag --count 200    # why the ODE fails
//! W=8 POLAR=1 cargo run --release -p traj-host --example few_step -- --cond --count 32 edm:steps=20,smax=0.3,...
//! ```
//!
//! A spec is `lang:every=K,T=T` (annealed Langevin, `SamplerSettings::subsampled`) or
//! `edm:key=value,...` (`traj_core::edm`): `steps`, `smax`, `smin`, `rho`, `step=euler|heun`,
//! `level=measured|nominal`, `churn`, and below `split` the low phase's `lstep` and `lchurn`.
//! `--diag` runs the probability-flow ODE diagnostics of `docs/sampling.md` ("Why the ODE
//! fails"); `--cond` conditioned guesses for 2005-08-15 + 200 d (`W` the guidance weight,
//! `POLAR` to start from the polar guess).
use std::path::{Path, PathBuf};
use traj_core::corrector::{Boundary, Settings};
use traj_core::edm::{EdmSettings, NoiseLevel, Step};
use traj_core::langevin::SamplerSettings;
use traj_core::metrics::{self, Propagator, TrajectoryView};
use traj_core::weights::WeightsView;
use traj_host::refine::refine_all;
use traj_host::sample::core_engine::{CoreSampler, Kernels, sample_core_with};

fn parse(spec: &str, schedule: &traj_core::weights::Schedule) -> CoreSampler {
    match try_parse(spec, schedule) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("few_step: {spec:?}: {e}");
            std::process::exit(2);
        }
    }
}

fn try_parse(spec: &str, schedule: &traj_core::weights::Schedule) -> Result<CoreSampler, String> {
    let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
    let kv: Vec<(String, String)> = rest
        .split(',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.split_once('=')
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .ok_or_else(|| format!("{s:?} is not key=value"))
        })
        .collect::<Result<_, _>>()?;
    for (k, v) in &kv {
        let words = ["step", "lstep", "level"];
        if !words.contains(&k.as_str()) && v.parse::<f64>().is_err() {
            return Err(format!("{k}={v}: not a number"));
        }
    }
    let get = |k: &str, d: f64| {
        kv.iter()
            .find(|(a, _)| a == k)
            .and_then(|(_, v)| v.parse::<f64>().ok())
            .unwrap_or(d)
    };
    match kind {
        "lang" => Ok(CoreSampler::Langevin(SamplerSettings::subsampled(
            schedule,
            get("every", 10.0) as u32,
            get("T", 1.0) as u32,
        ))),
        "edm" => {
            let word = |k: &str, d: &str| {
                kv.iter()
                    .find(|(a, _)| a == k)
                    .map(|(_, v)| v.clone())
                    .unwrap_or(d.into())
            };
            let st = |w: String| if w == "heun" { Step::Heun } else { Step::Euler };
            let level = if word("level", "measured") == "nominal" {
                NoiseLevel::Nominal
            } else {
                NoiseLevel::Measured
            };
            let high = traj_core::edm::Phase {
                step: st(word("step", "euler")),
                churn: get("churn", 0.0),
            };
            let low = traj_core::edm::Phase {
                step: st(word("lstep", &word("step", "euler"))),
                churn: get("lchurn", get("churn", 0.0)),
            };
            Ok(CoreSampler::Edm(EdmSettings {
                steps: get("steps", 10.0) as u32,
                sigma_max: get("smax", 10.0),
                sigma_min: get("smin", 1e-3),
                rho: get("rho", 7.0),
                level,
                high,
                low,
                split: get("split", 0.0),
            }))
        }
        other => Err(format!("unknown sampler {other:?} (lang or edm)")),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut count = 200usize;
    let mut seed = 7u64;
    let mut refine = false;
    let mut specs = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--count" => count = it.next().unwrap().parse().unwrap(),
            "--seed" => seed = it.next().unwrap().parse().unwrap(),
            "--refine" => refine = true,
            "--diag" | "--cond" => {}
            s => specs.push(s.to_string()),
        }
    }
    let threads = 2;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let raw = std::fs::read(PathBuf::from(traj_models::F32_TRAJW)).unwrap();
    let bytes = traj_export::flat::AlignedBytes::copy_from(&raw);
    let view = WeightsView::from_bytes(bytes.as_slice()).unwrap();
    let schedule = view.header().schedule;
    let reference = traj_host::evaluate::Reference::load(&root.join("runs/dataset-64")).unwrap();
    if args.iter().any(|a| a == "--cond") {
        use traj_core::conditioning::{Condition, Ends};
        let depart = traj_core::time::CalendarDate::ymd(2005, 8, 15).unwrap().to_mjd2000();
        let tof_s = 200.0 * traj_core::constants::DAY_S;
        let target = traj_host::generate::Target::of(depart, tof_s).unwrap();
        for spec in &specs {
            let w: f32 = std::env::var("W").ok().and_then(|v| v.parse().ok()).unwrap_or(1.0);
            let request = traj_host::generate::Request {
                condition: Condition {
                    depart_mjd2000: depart,
                    tof_s,
                    ends: Ends::Both,
                },
                count,
                seed,
                sampler: parse(spec, &schedule),
                start: if std::env::var("POLAR").is_ok() {
                    traj_host::generate::Start::Polar
                } else {
                    traj_host::generate::Start::Noise
                },
                guidance: w,
                shift: std::env::var("SHIFT").is_ok(),
                threads: 2,
                kernels: Kernels::Batched,
            };
            let d = traj_host::generate::generate(&view, &request, &|_, _, _| {}).unwrap();
            let n = d.nodes;
            let mut drns = Vec::new();
            let mut worst = vec![0usize; n];
            for g in d.trajectories.chunks_exact(5 * n) {
                let c = traj_host::generate::check(g, n, &target, tof_s).unwrap();
                drns.push(c.drn);
                // largest gap between consecutive nodes relative to median
                let gaps: Vec<f64> = (0..n - 1)
                    .map(|k| ((g[n + k + 1] - g[n + k]).powi(2) + (g[2 * n + k + 1] - g[2 * n + k]).powi(2)).sqrt())
                    .collect();
                let (ki, _) = gaps
                    .iter()
                    .enumerate()
                    .fold((0, 0.0), |a, (i, v)| if *v > a.1 { (i, *v) } else { a });
                worst[ki] += 1;
            }
            // Where the squared defect sits: the first, the last and the other segments,
            // positions and velocities apart.
            let mut parts = [[0f64; 2]; 3];
            for g in d.trajectories.chunks_exact(5 * n) {
                let v = TrajectoryView::new(g, n).unwrap();
                metrics::drn::segment_defects(&v, &Propagator::Kepler, |k, dd| {
                    let at = if k == 0 {
                        0
                    } else if k == n - 2 {
                        1
                    } else {
                        2
                    };
                    parts[at][0] += dd[0] * dd[0] + dd[1] * dd[1];
                    parts[at][1] += dd[2] * dd[2] + dd[3] * dd[3];
                })
                .unwrap();
            }
            let total: f64 = parts.iter().flatten().sum();
            println!(
                "share of the squared defect: first {:.2}/{:.2} last {:.2}/{:.2} interior {:.2}/{:.2} (position/velocity)",
                parts[0][0] / total,
                parts[0][1] / total,
                parts[1][0] / total,
                parts[1][1] / total,
                parts[2][0] / total,
                parts[2][1] / total
            );
            let m = drns.iter().sum::<f64>() / drns.len() as f64;
            println!(
                "{spec} w {w}: evals {} mean DRN {m:.3e}; largest-gap segment histogram: {:?}",
                d.evaluations,
                worst.iter().enumerate().filter(|(_, c)| **c > 0).collect::<Vec<_>>()
            );
        }
        return;
    }
    if args.iter().any(|a| a == "--diag") {
        run_diag(&view, &reference, count, seed);
        return;
    }
    for spec in &specs {
        let sampler = parse(spec, &schedule);
        let t0 = std::time::Instant::now();
        let d = match sample_core_with(
            &view,
            &sampler,
            None,
            None,
            seed,
            count,
            threads,
            Kernels::Batched,
            &|_, _, _| {},
        ) {
            Ok(d) => d,
            Err(e) => {
                println!("{spec}: {e}");
                continue;
            }
        };
        let secs = t0.elapsed().as_secs_f64();
        let n = d.nodes;
        let ev = traj_host::evaluate::evaluate(&d.trajectories, &reference, &Default::default());
        let mut drns: Vec<f64> = d
            .trajectories
            .chunks_exact(5 * n)
            .map(|t| {
                TrajectoryView::new(t, n)
                    .ok()
                    .and_then(|v| metrics::drn(&v, &Propagator::Kepler).ok())
                    .unwrap_or(f64::NAN)
            })
            .collect();
        let bad = drns.iter().filter(|d| d.is_nan() || **d >= 0.05).count();
        drns.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Greater));
        let med = drns[drns.len() / 2];
        let s = |k: &str| ev.summary.get(k).map_or(f64::NAN, |s| s.mean);
        let mut line = format!(
            "{spec:60} ev {:4} DRN {:.3e} med {:.2e} bad {:3} dv {:.2e}/{:.2e} W {:.2e} fail {} {:.1}s",
            d.evaluations,
            s("drn"),
            med,
            bad,
            s("dv1_scaled"),
            s("dv2_scaled"),
            ev.wasserstein.mean_scaled.unwrap_or(f64::NAN),
            ev.failures.any,
            secs
        );
        if refine {
            let mut g = d.trajectories.clone();
            for x in g.chunks_exact_mut(5 * n) {
                traj_core::corrector::uniform_node_times(x, n);
            }
            let r = refine_all(
                &mut g,
                n,
                Boundary::KeepEndpoints,
                &Settings::default(),
                threads,
                &|_, _| {},
            )
            .expect("not interrupted");
            let c: Vec<f64> = r
                .iter()
                .filter(|r| r.converged)
                .map(|r| f64::from(r.iterations))
                .collect();
            line += &format!(
                " conv {:.1}% it {:.2}",
                100.0 * c.len() as f64 / count as f64,
                c.iter().sum::<f64>() / c.len().max(1) as f64
            );
        }
        println!("{line}");
    }
}

/// Diagnostics of the deterministic sampler.
pub mod diag {
    use traj_core::langevin::Score;
    use traj_core::nn::Ncsnv2;
    use traj_core::nn::batch::{self, BatchScore, BatchScratch, Isa, Lanes};
    use traj_core::weights::WeightsView;

    pub struct Net<'a> {
        pub net: Ncsnv2<'a>,
        pub packed_buf: Vec<f32>,
        pub lanes: Vec<Lanes>,
    }
    impl<'a> Net<'a> {
        pub fn new(view: &WeightsView<'a>) -> Self {
            let h = view.header();
            let net = Ncsnv2::from_tensors(h.ngf as usize, h.nodes as usize, |n| view.get(n)).unwrap();
            let packed_buf = vec![0f32; net.batch_weights_len()];
            let lanes = vec![Lanes::ZERO; batch::lanes_len(h.ngf as usize, h.nodes as usize)];
            Net { net, packed_buf, lanes }
        }
        pub fn score(&mut self, xs: &[f32], sigma: f32) -> Vec<f32> {
            let mut buf = std::mem::take(&mut self.packed_buf);
            let packed = self.net.pack_batch_weights(&mut buf).unwrap();
            let mut out = vec![0f32; xs.len()];
            let mut s = BatchScore {
                net: &self.net,
                isa: Isa::detect(),
                packed: &packed,
                scratch: BatchScratch { lanes: &mut self.lanes },
            };
            s.score(xs, sigma, &mut out).unwrap();
            self.packed_buf = buf;
            out
        }
    }
}

fn drn_of_images(view: &WeightsView<'_>, images: &[f32]) -> Vec<f64> {
    let h = view.header();
    let n = h.nodes as usize;
    images
        .chunks(6 * n)
        .map(|im| {
            let mut c = im.to_vec();
            for v in c.iter_mut() {
                *v = v.clamp(0.0, 1.0);
            }
            let mut t = vec![0f64; 5 * n];
            traj_core::langevin::unscale(&h.scaling, &c, &mut t).unwrap();
            TrajectoryView::new(&t, n)
                .ok()
                .and_then(|v| metrics::drn(&v, &Propagator::Kepler).ok())
                .unwrap_or(f64::NAN)
        })
        .collect()
}

fn karras(n: u32, smax: f64, smin: f64, rho: f64) -> Vec<f64> {
    let (a, b) = (smax.powf(1.0 / rho), smin.powf(1.0 / rho));
    let mut v: Vec<f64> = (0..n)
        .map(|i| (a + i as f64 / (n - 1) as f64 * (b - a)).powf(rho))
        .collect();
    v.push(0.0);
    v
}

/// Heun along `sigmas` from `x`; returns the per-step denoised estimates if `trace`.
fn heun(net: &mut diag::Net<'_>, x: &mut [f32], sigmas: &[f64], trace: impl FnMut(usize, f64, &[f32], &[f32])) {
    heun_hold(net, x, sigmas, None, trace)
}

/// Heun; with `hold = Some(z5)`, row 5 (the padding row, 0 in the data) is set to sigma z5 before every evaluation.
fn heun_hold(
    net: &mut diag::Net<'_>,
    x: &mut [f32],
    sigmas: &[f64],
    hold: Option<&[f32]>,
    mut trace: impl FnMut(usize, f64, &[f32], &[f32]),
) {
    let n = 64;
    let len = 6 * n;
    let set = |x: &mut [f32], s: f64| {
        if let Some(z5) = hold {
            for (j, xb) in x.chunks_mut(len).enumerate() {
                for k in 0..n {
                    xb[5 * n + k] = s as f32 * z5[j * n + k];
                }
            }
        }
    };
    for i in 0..sigmas.len() - 1 {
        let (sc, sn) = (sigmas[i], sigmas[i + 1]);
        set(x, sc);
        let s1 = net.score(x, sc as f32);
        trace(i, sc, x, &s1);
        let ca = (sc * (sc - sn)) as f32;
        if sn > 0.0 {
            let mut t: Vec<f32> = x.iter().zip(&s1).map(|(a, b)| a + ca * b).collect();
            set(&mut t, sn);
            let s2 = net.score(&t, sn as f32);
            let (ha, hb) = ((0.5 * sc * (sc - sn)) as f32, (0.5 * sn * (sc - sn)) as f32);
            for ((xi, a), b) in x.iter_mut().zip(&s1).zip(&s2) {
                *xi = (*xi + ha * a) + hb * b;
            }
        } else {
            for (xi, a) in x.iter_mut().zip(&s1) {
                *xi += ca * a;
            }
        }
    }
}

/// Each image's noise level measured on its padding row (`edm::padding_noise`).
fn gauge(x: &[f32], n: usize) -> Vec<f64> {
    x.chunks(6 * n).map(traj_core::edm::padding_noise).collect()
}

fn run_diag(view: &WeightsView<'_>, reference: &traj_host::evaluate::Reference, count: usize, seed: u64) {
    let h = view.header();
    let n = h.nodes as usize;
    let len = 6 * n;
    let mut net = diag::Net::new(view);
    // Scaled data images of the held-out transfers.
    let sc = h.scaling;
    let mut data = Vec::new();
    for &i in reference.test.iter().take(count) {
        let t = reference.trajectory(i);
        let mut im = vec![0f32; len];
        for k in 0..n {
            im[k] = (t[k] / sc.t_max_s) as f32;
        }
        for row in 1..5 {
            let r = sc.ranges[row];
            for k in 0..n {
                im[row * n + k] = ((t[row * n + k] - r.min) / (r.max - r.min)) as f32;
            }
        }
        data.extend(im);
    }
    let count = data.len() / len;
    let bad = |d: &[f64]| d.iter().filter(|v| v.is_nan() || **v >= 0.05).count();
    let mean = |d: &[f64]| d.iter().filter(|v| v.is_finite()).sum::<f64>() / d.len() as f64;
    println!(
        "data: {count} held-out images, DRN mean {:.2e}",
        mean(&drn_of_images(view, &data))
    );
    let mut z = vec![0f32; data.len()];
    for (j, zb) in z.chunks_mut(len).enumerate() {
        traj_core::rng::NoiseStream::new(seed, j as u64).fill_gaussian(zb);
    }
    println!("A. Heun (rho 7, 20 steps) from data + sigma z, sigma down to 0.001:");
    for &s0 in &[10.0, 5.0, 3.0, 2.0, 1.0, 0.5, 0.3, 0.2, 0.1, 0.05] {
        let mut x: Vec<f32> = data.iter().zip(&z).map(|(a, b)| a + s0 as f32 * b).collect();
        heun(&mut net, &mut x, &karras(20, s0, 1e-3, 7.0), |_, _, _, _| {});
        let d = drn_of_images(view, &x);
        // distance to its own start
        let dist: f64 = x
            .chunks(len)
            .zip(data.chunks(len))
            .map(|(a, b)| {
                a.iter()
                    .zip(b)
                    .map(|(p, q)| ((p.clamp(0.0, 1.0) - q) as f64).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum::<f64>()
            / count as f64;
        println!(
            "  sigma_start {s0:5}: bad {:3}/{count}  mean DRN {:.2e}  mean |x - x0| {:.3}",
            bad(&d),
            mean(&d),
            dist
        );
    }
    let z5: Vec<f32> = z.chunks(len).flat_map(|zb| zb[5 * n..].to_vec()).collect();
    for &hold in &[false, true] {
        for &(steps, s0) in &[(20u32, 10.0), (10, 10.0), (20, 1.0), (40, 10.0)] {
            let mut x: Vec<f32> = z.iter().map(|b| 0.5 + s0 as f32 * b).collect();
            heun_hold(
                &mut net,
                &mut x,
                &karras(steps, s0, 1e-3, 7.0),
                hold.then_some(&z5[..]),
                |_, _, _, _| {},
            );
            for xb in x.chunks_mut(len) {
                for k in 0..n {
                    xb[5 * n + k] = xb[5 * n + k].clamp(0.0, 1.0);
                }
            }
            let d = drn_of_images(view, &x);
            let mut sd = d.clone();
            sd.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Greater));
            println!(
                "  hold row 5 {hold}: Heun {steps} steps from {s0}: bad {:3}/{count} mean DRN {:.2e} median {:.2e} p90 {:.2e}",
                bad(&d),
                mean(&d),
                sd[count / 2],
                sd[count * 9 / 10]
            );
        }
    }
    {
        let mut x: Vec<f32> = z.iter().map(|b| 0.5 + 10.0 * b).collect();
        heun(&mut net, &mut x, &karras(20, 10.0, 1e-3, 7.0), |_, _, _, _| {});
        let d = drn_of_images(view, &x);
        let rms5 = |x: &[f32]| gauge(x, n);
        let r = rms5(&x);
        let (mut g, mut b) = (Vec::new(), Vec::new());
        for j in 0..count {
            if d[j] < 0.05 { g.push(r[j]) } else { b.push(r[j]) }
        }
        g.sort_by(|a, b| a.partial_cmp(b).unwrap());
        b.sort_by(|a, b| a.partial_cmp(b).unwrap());
        println!(
            "  after Heun 20: rms row 5 good median {:.2e} max {:.2e}; bad min {:.2e} median {:.2e}",
            g[g.len() / 2],
            g[g.len() - 1],
            b[0],
            b[b.len() / 2]
        );
        for it in 0..8 {
            let r = rms5(&x);
            // per-chain denoise at its own row-5 noise level
            let mut out = vec![0f32; x.len()];
            for j in 0..count {
                let sa = r[j].max(1e-3);
                let sc = net.score(&x[j * len..(j + 1) * len], sa as f32);
                for k in 0..len {
                    out[j * len + k] = x[j * len + k] + (sa * sa) as f32 * sc[k];
                }
            }
            x = out;
            let d = drn_of_images(view, &x);
            let mut sd = d.clone();
            sd.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Greater));
            println!(
                "  self-gauged denoise {it}: bad {:3} mean DRN {:.2e} median {:.2e} rms5 median {:.2e}",
                bad(&d),
                mean(&d),
                sd[count / 2],
                {
                    let mut r = rms5(&x);
                    r.sort_by(|a, b| a.partial_cmp(b).unwrap());
                    r[count / 2]
                }
            );
        }
    }
    println!("B. Heun from 0.5 + 10 z (rho 7, 20 steps): per step, good vs bad chains");
    let sig = karras(20, 10.0, 1e-3, 7.0);
    let mut x: Vec<f32> = z.iter().map(|b| 0.5 + 10.0 * b).collect();
    let mut rec: Vec<(f64, Vec<f32>, Vec<f32>)> = Vec::new();
    heun(&mut net, &mut x, &sig, |_, s, x, sc| {
        rec.push((s, x.to_vec(), sc.to_vec()))
    });
    let fin = drn_of_images(view, &x);
    let is_bad: Vec<bool> = fin.iter().map(|v| v.is_nan() || *v >= 0.05).collect();
    println!("  bad {}/{count}", bad(&fin));
    // final image row means good vs bad
    for row in 0..6 {
        let m = |b: bool| {
            let (mut s, mut c) = (0.0, 0);
            for (j, im) in x.chunks(len).enumerate() {
                if is_bad[j] == b {
                    for k in 0..n {
                        s += im[row * n + k].clamp(0.0, 1.0) as f64;
                        c += 1;
                    }
                }
            }
            s / c.max(1) as f64
        };
        let dm = {
            let mut s = 0.0;
            for im in data.chunks(len) {
                for k in 0..n {
                    s += im[row * n + k] as f64;
                }
            }
            s / (count * n) as f64
        };
        println!(
            "  row {row}: final mean good {:.3} bad {:.3} data {:.3}",
            m(false),
            m(true),
            dm
        );
    }
    for (s, xs, _) in rec.iter().skip(6) {
        let mut line = format!("  sigma {s:8.4} bad chains per row (mean x, mean |x - clamp x|):");
        for row in 0..6 {
            let (mut m, mut o, mut c) = (0.0, 0.0, 0);
            for j in (0..count).filter(|&j| is_bad[j]) {
                for k in 0..n {
                    let v = xs[j * len + row * n + k] as f64;
                    m += v;
                    o += (v - v.clamp(0.0, 1.0)).abs();
                    c += 1;
                }
            }
            line += &format!(" r{row} {:.3}/{:.3}", m / c as f64, o / c as f64);
        }
        println!("{line}");
    }
    {
        let mut line = String::from("  final unclamped, bad:");
        for row in 0..6 {
            let (mut m, mut o, mut c) = (0.0, 0.0, 0);
            for j in (0..count).filter(|&j| is_bad[j]) {
                for k in 0..n {
                    let v = x[j * len + row * n + k] as f64;
                    m += v;
                    o += (v - v.clamp(0.0, 1.0)).abs();
                    c += 1;
                }
            }
            line += &format!(" r{row} {:.3}/{:.3}", m / c as f64, o / c as f64);
        }
        println!("{line}");
        let j = (0..count).find(|&j| is_bad[j]).unwrap();
        for row in 0..6 {
            println!(
                "  bad sample {j} row {row}: {:?}",
                &x[j * len + row * n..j * len + row * n + 16]
                    .iter()
                    .map(|v| (v * 1000.0).round() / 1000.0)
                    .collect::<Vec<_>>()
            );
        }
    }
    println!(
        "  the measured level (padding-row rms) over the nominal sigma, median of the good and of the failing chains:"
    );
    for (s, xs, _) in &rec {
        let g = gauge(xs, n);
        let median = |bad_ones: bool| {
            let mut v: Vec<f64> = (0..count)
                .filter(|&j| is_bad[j] == bad_ones)
                .map(|j| g[j] / s)
                .collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        println!(
            "    sigma {s:9.4}: good {:7.2}  failing {:7.2}",
            median(false),
            median(true)
        );
    }
    for (s, xs, scs) in &rec {
        let (mut g, mut b) = ((0.0, 0.0, 0.0, 0usize), (0.0, 0.0, 0.0, 0usize));
        for j in 0..count {
            let xi = &xs[j * len..(j + 1) * len];
            let si = &scs[j * len..(j + 1) * len];
            let eps = si.iter().map(|v| ((*v as f64) * s).powi(2)).sum::<f64>().sqrt() / (len as f64).sqrt();
            // denoised estimate distance to final, and range violation
            let d0: Vec<f64> = xi.iter().zip(si).map(|(a, q)| *a as f64 + s * s * *q as f64).collect();
            let to_final = d0
                .iter()
                .zip(&x[j * len..(j + 1) * len])
                .map(|(a, q)| (a - q.clamp(0.0, 1.0) as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            let outside = d0.iter().map(|v| (v - v.clamp(0.0, 1.0)).abs()).sum::<f64>() / len as f64;
            let acc = if is_bad[j] { &mut b } else { &mut g };
            acc.0 += eps;
            acc.1 += to_final;
            acc.2 += outside;
            acc.3 += 1;
        }
        let f = |a: (f64, f64, f64, usize)| {
            let c = a.3.max(1) as f64;
            format!(
                "|sigma s|/sqrt(D) {:.3} |D(x)-x_end| {:.3} D outside [0,1] {:.3}",
                a.0 / c,
                a.1 / c,
                a.2 / c
            )
        };
        println!("  sigma {s:9.4}: good {}  bad {}", f(g), f(b));
    }
}

//! What limits the DRN of generated transfers: the model's accuracy at the small noise
//! levels, or the large-noise part of the chain that finds a transfer at all?
//!
//! Held-out dataset images (exact transfers, DRN ~ 1e-16) are perturbed at a level of the
//! schedule, `x = x_data + sigma_i z`, and annealed Langevin runs from there to the end of the
//! paper's schedule (traj-core, `langevin::anneal_from`, T = 5, eps and the final denoising
//! step from the weights header). The DRN (Kepler) of the result says how well the model
//! repairs a transfer from that level on; the row "perturbed" is the DRN of `x` itself. If
//! even the last level (sigma_L = 0.01, 6 evaluations) leaves a DRN near the generated
//! samples', the small-noise score is the limit, not the number of training steps spent on
//! the large levels.
//!
//! A second table takes one denoising step, `D(x) = x + sigma^2 s(x, sigma)` (Tweedie's
//! estimate of the clean image), from `x = x_data + sigma z` at levels on and below the
//! schedule: if the DRN of `D(x)` shrinks with sigma, a smaller sigma_L (trained) lowers the
//! floor; if it stays flat, the network's precision is the limit. The columns split the error
//! by row: the DRN with the time row put back to the data's, and the RMS residual per row
//! in scaled units.
//!
//! `cargo run --release -p traj-host --example denoise_floor -- WEIGHTS.trajw DATASET_DIR [COUNT] [--tweedie-only] [--chain-levels 320,300,...]`

use std::path::PathBuf;

use tch::Device;
use traj_core::langevin::{self, SamplerSettings};
use traj_core::metrics::{self, Propagator, TrajectoryView};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::weights::WeightsView;
use traj_export::flat::AlignedBytes;

fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (
        m,
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt(),
    )
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [weights, dataset] = [0, 1].map(|i| args.get(i).map(PathBuf::from));
    let (Some(weights), Some(dataset)) = (weights, dataset) else {
        return Err("usage: denoise_floor WEIGHTS.trajw DATASET_DIR [COUNT]".into());
    };
    let count: usize = args
        .get(2)
        .map_or(Ok(100), |c| c.parse())
        .map_err(|e| format!("COUNT: {e}"))?;
    let bytes = std::fs::read(&weights).map_err(|e| format!("{}: {e}", weights.display()))?;
    let aligned = AlignedBytes::copy_from(&bytes);
    let view = WeightsView::from_bytes(aligned.as_slice()).map_err(|e| format!("{e:?}"))?;
    let h = view.header();
    let n = h.nodes as usize;
    let net = Ncsnv2::new(&view).map_err(|e| format!("{e:?}"))?;
    let data = traj_host::train::data::load(&dataset, n as i64, Device::Cpu).map_err(|e| e.to_string())?;
    let test = Vec::<f32>::try_from(data.test.reshape([-1])).map_err(|e| e.to_string())?;
    let count = count.min(test.len() / (6 * n));
    let settings = SamplerSettings::from_schedule(&h.schedule);
    let drn_of = |image: &[f32]| -> f64 {
        let traj = unscaled(&h.scaling, image);
        TrajectoryView::new(&traj, n)
            .and_then(|t| metrics::drn(&t, &Propagator::Kepler))
            .unwrap_or(f64::NAN)
    };
    let data_drn: Vec<f64> = test.chunks_exact(6 * n).take(count).map(drn_of).collect();
    println!(
        "{count} held-out transfers; their own DRN: mean {:.2e}",
        mean_std(&data_drn).0
    );
    tweedie_table(&net, &h.scaling, &test, n, count, &drn_of)?;
    if args.iter().any(|a| a == "--tweedie-only") {
        return Ok(());
    }
    println!(
        "\n| start level i | sigma_i | evaluations | DRN perturbed (mean) | DRN after the chain (mean +- std) | dv1 / dv2 scaled after |"
    );
    println!("| ---: | ---: | ---: | ---: | ---: | ---: |");
    let levels = h.schedule.levels;
    let starts: Vec<u32> = match args.iter().position(|a| a == "--chain-levels") {
        Some(i) => args
            .get(i + 1)
            .ok_or("--chain-levels needs a list such as 320,300,280")?
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<u32>()
                    .map_err(|_| format!("--chain-levels: not a level: {v:?}"))
            })
            .collect::<Result<_, _>>()?,
        None => vec![levels - 1, 218, 173, 131, 86, 45],
    };
    for first in starts {
        let sigma = h.schedule.sigma(first).ok_or("level outside the schedule")?;
        let results = std::sync::Mutex::new(Vec::new());
        let next = std::sync::atomic::AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..2 {
                s.spawn(|| {
                    let mut scratch = vec![0f32; langevin::scratch_len(net.ngf(), n)];
                    let mut z = vec![0f32; 6 * n];
                    loop {
                        let j = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if j >= count {
                            return;
                        }
                        let mut stream = NoiseStream::new(11, j as u64);
                        stream.fill_gaussian(&mut z);
                        let mut x: Vec<f32> = test[j * 6 * n..][..6 * n]
                            .iter()
                            .zip(&z)
                            .map(|(d, z)| d + sigma as f32 * z)
                            .collect();
                        let before = drn_of(&x);
                        let stats = langevin::anneal_from(
                            &net,
                            &h.schedule,
                            &settings,
                            first,
                            &mut stream,
                            &mut scratch,
                            &mut x,
                        )
                        .expect("chain");
                        let traj = unscaled(&h.scaling, &x);
                        let dv = TrajectoryView::new(&traj, n)
                            .and_then(|t| metrics::lambert_comparison(&t))
                            .map(|c| (c.dv1_scaled, c.dv2_scaled))
                            .unwrap_or((f64::NAN, f64::NAN));
                        results
                            .lock()
                            .expect("results")
                            .push((before, drn_of(&x), stats.evaluations, dv));
                    }
                });
            }
        });
        let r = results.into_inner().expect("results");
        let before: Vec<f64> = r.iter().map(|t| t.0).collect();
        let after: Vec<f64> = r.iter().map(|t| t.1).collect();
        let (m, sd) = mean_std(&after);
        let dv1: Vec<f64> = r.iter().map(|t| t.3.0).collect();
        let dv2: Vec<f64> = r.iter().map(|t| t.3.1).collect();
        println!(
            "| {first} | {sigma:.4} | {} | {:.2e} | {m:.2e} +- {sd:.1e} | {:.2e} / {:.2e} |",
            r[0].2,
            mean_std(&before).0,
            mean_std(&dv1).0,
            mean_std(&dv2).0
        );
    }
    Ok(())
}

/// The clamped scaled image `[6, n]` in the dataset's units `[5, n]`.
fn unscaled(scaling: &traj_core::weights::Scaling, image: &[f32]) -> Vec<f64> {
    let mut traj = vec![0f64; 5 * (image.len() / 6)];
    let clamped: Vec<f32> = image.iter().map(|v| v.clamp(0.0, 1.0)).collect();
    langevin::unscale(scaling, &clamped, &mut traj).expect("unscale");
    traj
}

/// One denoising step `D(x) = x + sigma^2 s(x, sigma)` from `x = x_data + sigma z`.
fn tweedie_table(
    net: &Ncsnv2<'_>,
    scaling: &traj_core::weights::Scaling,
    test: &[f32],
    n: usize,
    count: usize,
    drn_of: &(dyn Fn(&[f32]) -> f64 + Sync),
) -> Result<(), String> {
    println!(
        "\n| sigma | DRN of D(x) | DRN, data's time row | dv1 / dv2 scaled | RMS residual t, x, y, vx, vy (scaled) |"
    );
    println!("| ---: | ---: | ---: | ---: | ---: |");
    for sigma in [
        0.001f32, 0.0015, 0.002, 0.003, 0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.1,
    ] {
        let mut scratch = vec![0f32; Ncsnv2::scratch_len(net.ngf(), n)];
        let (mut drn, mut drn_t, mut dv1, mut dv2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut sq = [0f64; 5];
        for j in 0..count {
            let clean = &test[j * 6 * n..][..6 * n];
            let mut z = vec![0f32; 6 * n];
            NoiseStream::new(13, j as u64).fill_gaussian(&mut z);
            let x: Vec<f32> = clean.iter().zip(&z).map(|(d, z)| d + sigma * z).collect();
            let mut s = vec![0f32; 6 * n];
            net.forward(&x, sigma, &mut scratch, &mut s)
                .map_err(|e| format!("{e:?}"))?;
            let mut d: Vec<f32> = x.iter().zip(&s).map(|(x, s)| x + sigma * sigma * s).collect();
            for r in 0..5 {
                for k in 0..n {
                    let e = f64::from(d[r * n + k] - clean[r * n + k]);
                    sq[r] += e * e;
                }
            }
            drn.push(drn_of(&d));
            let traj = unscaled(scaling, &d);
            if let Ok(c) = TrajectoryView::new(&traj, n).and_then(|t| metrics::lambert_comparison(&t)) {
                dv1.push(c.dv1_scaled);
                dv2.push(c.dv2_scaled);
            }
            d[..n].copy_from_slice(&clean[..n]);
            drn_t.push(drn_of(&d));
        }
        let rms: Vec<String> = sq
            .iter()
            .map(|s| format!("{:.1e}", (s / (count * n) as f64).sqrt()))
            .collect();
        println!(
            "| {sigma} | {:.2e} | {:.2e} | {:.2e} / {:.2e} | {} |",
            mean_std(&drn).0,
            mean_std(&drn_t).0,
            mean_std(&dv1).0,
            mean_std(&dv2).0,
            rms.join(", ")
        );
    }
    Ok(())
}

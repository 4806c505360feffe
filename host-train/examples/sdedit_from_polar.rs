//! Conditioned guesses started from the polar-interpolation baseline instead of noise
//! (SDEdit): the baseline of the requested ends plus `sigma z` at a chosen level, then guided
//! inpainting (`langevin::anneal_from_inpainted`) down the rest of the schedule; for six
//! (date, time of flight) pairs of the 2005 window, 4 guesses each: mean DRN and how many the
//! corrector takes to the Lambert arc (boundary (b)). Each argument is
//! `FIRST_LEVEL,LEVEL_EVERY,T,GUIDANCE`:
//!
//! ```text
//! cargo run --release -p traj-host --example sdedit_from_polar -- 131,1,5,32 131,13,5,32 131,5,1,32
//! ```

use traj_core::conditioning::{Condition, Ends, known_entries, scale_value};
use traj_core::corrector::{Boundary, Settings};
use traj_core::langevin::{self, Known, SamplerSettings};
use traj_core::metrics::{self, Propagator, TrajectoryView};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::weights::WeightsView;

fn main() {
    let raw = std::fs::read(traj_models::F32_TRAJW).unwrap();
    let bytes = traj_export::flat::AlignedBytes::copy_from(&raw);
    let view = WeightsView::from_bytes(bytes.as_slice()).unwrap();
    let h = *view.header();
    let n = h.nodes as usize;
    let net = Ncsnv2::new(&view).unwrap();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let pairs = [
        (1961.0, 215.0),
        (2053.0, 200.0),
        (1900.0, 135.0),
        (2100.0, 255.0),
        (2000.0, 175.0),
        (1850.0, 175.0),
    ];
    for spec in &args {
        let p: Vec<f64> = spec.split(',').map(|x| x.parse().unwrap()).collect();
        let (first, every, steps, w) = (p[0] as u32, p[1] as u32, p[2] as u32, p[3] as f32);
        let settings = SamplerSettings::subsampled(&h.schedule, every, steps);
        let sigma = h.schedule.sigma(first).unwrap();
        let mut scratch = vec![0f32; langevin::guided_scratch_len(8, n)];
        let (mut drns, mut conv, mut pol, mut evals) = (vec![], 0, vec![], 0);
        for (pi, &(dep, tof_d)) in pairs.iter().enumerate() {
            let c = Condition {
                depart_mjd2000: dep,
                tof_s: tof_d * 86400.0,
                ends: Ends::Both,
            };
            let (mut values, mut mask) = (vec![0f32; 6 * n], vec![false; 6 * n]);
            known_entries(&h.scaling, &c, &mut values, &mut mask).unwrap();
            let b = Boundary::Ephemeris {
                depart_mjd2000: dep,
                tof_s: c.tof_s,
            };
            let ends = traj_host::refine::Ends::of(&vec![0.0; 5 * n], n, b).unwrap();
            let polar = traj_host::refine::polar(&ends);
            pol.push(metrics::drn(&TrajectoryView::new(&polar, n).unwrap(), &Propagator::Kepler).unwrap());
            let mut guess = vec![0f32; 6 * n];
            for k in 0..n {
                guess[k] = (polar[k] / h.scaling.t_max_s) as f32;
            }
            for row in 1..5 {
                for k in 0..n {
                    guess[row * n + k] = scale_value(&h.scaling, row, polar[row * n + k]);
                }
            }
            for j in 0..4u64 {
                let mut stream = NoiseStream::new(7, 100 * pi as u64 + j);
                let mut img = guess.clone();
                let mut z = vec![0f32; 6 * n];
                stream.fill_gaussian(&mut z);
                for (x, z) in img.iter_mut().zip(&z) {
                    *x += z * sigma as f32;
                }
                let st = langevin::anneal_from_inpainted(
                    &net,
                    &h.schedule,
                    &settings,
                    first,
                    Known {
                        values: &values,
                        known: &mask,
                        guidance: w,
                        shift: None,
                    },
                    &mut stream,
                    &mut scratch,
                    &mut img,
                )
                .unwrap();
                evals = st.evaluations;
                let mut traj = vec![0f64; 5 * n];
                langevin::unscale(&h.scaling, &img, &mut traj).unwrap();
                drns.push(metrics::drn(&TrajectoryView::new(&traj, n).unwrap(), &Propagator::Kepler).unwrap());
                let r = traj_host::refine::refine_one(&mut traj, n, b, &Settings::default());
                if r.converged && r.lambert_dv_scaled.is_some_and(|d| d <= 1e-6) {
                    conv += 1;
                }
            }
        }
        let mean = drns.iter().sum::<f64>() / drns.len() as f64;
        println!(
            "{spec}: start sigma {sigma:.3}, {evals} evals: mean DRN {mean:.3e}, Lambert {conv}/{} (polar DRN {:.2e})",
            drns.len(),
            pol.iter().sum::<f64>() / pol.len() as f64
        );
    }
}

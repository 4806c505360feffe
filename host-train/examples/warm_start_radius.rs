//! How far from a converged minimum-fuel solution a warm start may be and still converge:
//! the solution's decision vector perturbed by Gaussian noise of each size (then normalised),
//! solved from each smoothing start, with the fraction converged to the same mass and the
//! propagations per solve.
//!
//!     cargo run --release -p traj-host --example warm_start_radius -- [DEPART_MJD2000 TOF_DAYS TRIALS]

use std::time::Instant;

use traj_core::ephemeris::Body;
use traj_core::lowthrust::{Objective, Problem, SolveOptions, Spacecraft, random_restarts, solve_from};
use traj_core::rng::SplitMix64;

fn gaussian(rng: &mut SplitMix64) -> f64 {
    let u = ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let v = ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (depart, tof_days, trials) = match args.as_slice() {
        [d, t, n] => (*d, *t, *n as usize),
        _ => (2008.0, 400.0, 20),
    };
    let p = Problem::between_bodies(
        Body::Earth,
        Body::Mars,
        depart,
        tof_days * 86_400.0,
        Spacecraft::DEFAULT,
        Objective::Fuel,
    )
    .unwrap();
    let mut best = None;
    let _ = random_restarts(&p, 8, 1, &SolveOptions::default(), |_, s| {
        if s.converged && best.is_none_or(|b: traj_core::lowthrust::Solution| s.m_final_kg > b.m_final_kg) {
            best = Some(*s);
        }
        std::ops::ControlFlow::Continue(())
    });
    let best = best.expect("a random start converges");
    println!(
        "request {depart} + {tof_days} d: best of 8 random starts {:.6} kg",
        best.m_final_kg
    );
    println!("noise   eps_start  converged  same-mass  propagations/solve  ms/solve");
    let mut rng = SplitMix64::new(7);
    for sigma in [1e-3, 3e-3, 1e-2, 3e-2, 1e-1] {
        let starts: Vec<[f64; 9]> = (0..trials)
            .map(|_| {
                let mut x = best.x;
                for v in x.iter_mut().take(8) {
                    *v += sigma * gaussian(&mut rng);
                }
                let n = x[..8].iter().map(|v| v * v).sum::<f64>().sqrt();
                x[..8].iter_mut().for_each(|v| *v /= n);
                x
            })
            .collect();
        for eps_start in [1e-5, 1e-3, 1e-2, 1e-1, 1.0] {
            let o = SolveOptions {
                eps_start,
                ..SolveOptions::default()
            };
            let (mut conv, mut same, mut props) = (0, 0, 0u64);
            let t = Instant::now();
            for x in &starts {
                let s = solve_from(&p, x, &o).unwrap();
                props += u64::from(s.propagations);
                if s.converged {
                    conv += 1;
                    if (s.m_final_kg - best.m_final_kg).abs() < 1e-3 {
                        same += 1;
                    }
                }
            }
            println!(
                "{sigma:<7} {eps_start:<10} {conv:>3}/{trials:<5} {same:>3}/{trials:<5} {:>10.1} {:>14.2}",
                props as f64 / trials as f64,
                1e3 * t.elapsed().as_secs_f64() / trials as f64
            );
        }
    }
}

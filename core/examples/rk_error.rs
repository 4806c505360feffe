//! Error of the fixed-step RK DRN against the exact Kepler DRN on the dataset's exact arcs,
//! versus steps per half segment: the table behind `metrics::DEFAULT_RK`.
//!
//! `cargo run --release -p traj-core --example rk_error`
//!
//! Arcs: every 5th departure date x every 3rd time of flight of the paper's grid (the
//! 175-185 deg band skipped), sampled at n nodes by Kepler. Since the arcs are exact, the
//! RK DRN is the RK error itself (the Kepler DRN is ~1e-16).

use traj_core::constants::{DAY_S, MU_SUN_KM3_S2, RAD_PER_DEG};
use traj_core::ephemeris::{Body, position_planar_km};
use traj_core::lambert::{self, Direction};
use traj_core::metrics::{Propagator, TrajectoryView, drn};
use traj_core::rk::Method;
use traj_core::{PlanarState, kepler};

fn arcs(n: usize) -> Vec<Vec<f64>> {
    let mut out = Vec::new();
    for d in (0..366).step_by(5) {
        let dep = 1827.0 + d as f64;
        let r1 = position_planar_km(Body::Earth, dep).unwrap();
        for k in (0..76).step_by(3) {
            let tof = 120.0 + 2.0 * k as f64;
            let r2 = position_planar_km(Body::Mars, dep + tof).unwrap();
            let angle = lambert::transfer_angle_rad(r1, r2, Direction::Prograde) / RAD_PER_DEG;
            if (175.0..=185.0).contains(&angle) {
                continue;
            }
            let sol = lambert::solve(r1, r2, tof * DAY_S, MU_SUN_KM3_S2, Direction::Prograde).unwrap();
            let s0 = PlanarState { r: r1, v: sol.v1 };
            let mut rows = vec![0.0; 5 * n];
            kepler::sample_arc(&s0, tof * DAY_S, MU_SUN_KM3_S2, &mut rows).unwrap();
            out.push(rows);
        }
    }
    out
}

fn worst(arcs: &[Vec<f64>], n: usize, p: Propagator) -> f64 {
    arcs.iter()
        .map(|a| drn(&TrajectoryView::new(a, n).unwrap(), &p).unwrap())
        .fold(0.0, f64::max)
}

fn main() {
    println!(
        "max DRN over {} arcs of the grid, exact arcs (so the value is the propagator's error)",
        arcs(16).len()
    );
    println!("| nodes | Kepler | RK8 x1 | RK8 x2 | RK8 x4 | RK8 x8 | RK4 x4 | RK4 x16 | RK4 x64 |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for n in [16, 64, 256, 1024] {
        let a = arcs(n);
        let mut row = format!("| {n} | {:.1e}", worst(&a, n, Propagator::Kepler));
        for s in [1, 2, 4, 8] {
            row += &format!(
                " | {:.1e}",
                worst(
                    &a,
                    n,
                    Propagator::Rk {
                        method: Method::Rk8,
                        steps: s
                    }
                )
            );
        }
        for s in [4, 16, 64] {
            row += &format!(
                " | {:.1e}",
                worst(
                    &a,
                    n,
                    Propagator::Rk {
                        method: Method::Rk4,
                        steps: s
                    }
                )
            );
        }
        println!("{row} |");
    }
}

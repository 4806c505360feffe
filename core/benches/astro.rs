//! Astrodynamics micro-benchmarks for `traj-core` (criterion).
//!
//! Run all: `cargo bench -p traj-core --bench astro`; one group: append `-- lambert`.
//!
//! Groups (one function each, registered in `criterion_group!` at the bottom):
//! - `lambert`: all 27,816 Earth->Mars problems of the reference grid
//!   (`tests/data/pykep_earth_mars_grid.csv`), zero-revolution
//!   prograde, solved by `traj_core::lambert::solve` and by the `lambert_izzo` crate (3-D,
//!   z = 0, short/long way chosen to match prograde). Throughput is per solve.
//!   Measured on the 2-core x86-64 dev VM (shared, so noisy): traj_core about 195-215 ns per
//!   solve, lambert_izzo 2.0 about 340 ns (ratio 0.57-0.63); by process CPU time over 300
//!   passes, 185-205 ns against 385-415 ns.
//! - `kepler`: exact propagation of 1,000 grid transfers' departure states (km, km/s) by a
//!   64-node half segment (TOF / 126) and by the whole time of flight.
//! - `rk`: the same half segments with the fixed-step RK8 (2 steps, the DRN default) and RK4
//!   (16 steps).
//! - `drn`: the DRN of one 64-node dataset trajectory with Kepler and with the RK default.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use traj_core::Vec2;
use traj_core::constants::{DAY_S, MU_SUN_KM3_S2, MU_SUN_M3_S2};
use traj_core::lambert::{self, Direction};
use traj_core::metrics::{self, DEFAULT_RK, Propagator, TrajectoryView};
use traj_core::rk::{self, Method};
use traj_core::{PlanarState, kepler};

/// One grid problem: positions in m, time of flight in s.
#[derive(Clone, Copy)]
struct Problem {
    r1: Vec2,
    r2: Vec2,
    tof_s: f64,
}

/// The 27,816 (r1, r2, tof) of the reference grid, read from the pykep oracle CSV.
fn grid_problems() -> Vec<Problem> {
    // The oracle table of the cross-crate tests (tests/data/README.md).
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/pykep_earth_mars_grid.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {} ({e})", path.display()));
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.trim().parse().expect("number")).collect();
            Problem {
                r1: Vec2::new(f[2], f[3]),
                r2: Vec2::new(f[4], f[5]),
                tof_s: f[1] * DAY_S,
            }
        })
        .collect()
}

fn lambert_group(c: &mut Criterion) {
    let problems = grid_problems();
    assert_eq!(problems.len(), 27_816);
    // lambert_izzo takes the plane from r1 x r2 and the way explicitly: prograde (about +z) is
    // the short way when (r1 x r2).z > 0 and the long way otherwise.
    let izzo_inputs: Vec<lambert_izzo::LambertInput> = problems
        .iter()
        .map(|p| lambert_izzo::LambertInput {
            r1: [p.r1.x, p.r1.y, 0.0],
            r2: [p.r2.x, p.r2.y, 0.0],
            tof: p.tof_s,
            mu: MU_SUN_M3_S2,
            way: if p.r1.x * p.r2.y - p.r1.y * p.r2.x > 0.0 {
                lambert_izzo::TransferWay::Short
            } else {
                lambert_izzo::TransferWay::Long
            },
            revolutions: lambert_izzo::RevolutionBudget::SingleOnly,
        })
        .collect();

    // Both solvers must agree before their speed is worth comparing.
    for (p, input) in problems.iter().zip(&izzo_inputs) {
        let ours = lambert::solve(p.r1, p.r2, p.tof_s, MU_SUN_M3_S2, Direction::Prograde).unwrap();
        let theirs = lambert_izzo::lambert(input).unwrap().single;
        let d = (ours.v1 - Vec2::new(theirs.v1[0], theirs.v1[1])).norm() / ours.v1.norm();
        assert!(d < 1e-6 && theirs.v1[2] == 0.0, "solvers disagree: {d:e}");
    }

    let mut group = c.benchmark_group("lambert");
    group.throughput(Throughput::Elements(problems.len() as u64));
    group.bench_function("traj_core_grid", |b| {
        b.iter(|| {
            for p in &problems {
                let _ = black_box(lambert::solve(
                    black_box(p.r1),
                    black_box(p.r2),
                    black_box(p.tof_s),
                    MU_SUN_M3_S2,
                    Direction::Prograde,
                ));
            }
        });
    });
    group.bench_function("lambert_izzo_grid", |b| {
        b.iter(|| {
            for input in &izzo_inputs {
                let _ = black_box(lambert_izzo::lambert(black_box(input)));
            }
        });
    });
    group.finish();
}

/// Departure states (km, km/s) and times of flight (s) of every 27th grid problem outside
/// the 175-185 deg band (1,000 transfers).
fn transfer_states() -> Vec<(PlanarState, f64)> {
    grid_problems()
        .into_iter()
        .filter(|p| {
            let a = lambert::transfer_angle_rad(p.r1, p.r2, Direction::Prograde).to_degrees();
            !(175.0..=185.0).contains(&a)
        })
        .step_by(26)
        .take(1000)
        .map(|p| {
            let (r1, r2) = (p.r1 / 1000.0, p.r2 / 1000.0);
            let sol = lambert::solve(r1, r2, p.tof_s, MU_SUN_KM3_S2, Direction::Prograde).expect("grid solves");
            (PlanarState { r: r1, v: sol.v1 }, p.tof_s)
        })
        .collect()
}

fn kepler_group(c: &mut Criterion) {
    let states = transfer_states();
    let mut group = c.benchmark_group("kepler");
    group.throughput(Throughput::Elements(states.len() as u64));
    for (name, fraction) in [("half_segment_64", 1.0 / 126.0), ("whole_tof", 1.0)] {
        group.bench_function(name, |b| {
            b.iter(|| {
                for (s, tof) in &states {
                    black_box(kepler::propagate(black_box(s), tof * fraction, MU_SUN_KM3_S2).ok());
                }
            })
        });
    }
    group.finish();
}

fn rk_group(c: &mut Criterion) {
    let states = transfer_states();
    let mut group = c.benchmark_group("rk");
    group.throughput(Throughput::Elements(states.len() as u64));
    for (name, method, steps) in [
        ("rk8_x2_half_segment_64", Method::Rk8, 2),
        ("rk4_x16_half_segment_64", Method::Rk4, 16),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                for (s, tof) in &states {
                    black_box(rk::propagate_two_body(black_box(s), tof / 126.0, MU_SUN_KM3_S2, method, steps).ok());
                }
            })
        });
    }
    group.finish();
}

fn drn_group(c: &mut Criterion) {
    let (s0, tof) = transfer_states()[500];
    let n = 64;
    let mut rows = vec![0.0; 5 * n];
    kepler::sample_arc(&s0, tof, MU_SUN_KM3_S2, &mut rows).expect("propagates");
    let view = TrajectoryView::new(&rows, n).expect("valid");
    let mut group = c.benchmark_group("drn");
    group.throughput(Throughput::Elements(1));
    group.bench_function("kepler_64_nodes", |b| {
        b.iter(|| black_box(metrics::drn(black_box(&view), &Propagator::Kepler)))
    });
    group.bench_function("rk8_x2_64_nodes", |b| {
        b.iter(|| black_box(metrics::drn(black_box(&view), &DEFAULT_RK)))
    });
    group.finish();
}

criterion_group!(benches, lambert_group, kepler_group, rk_group, drn_group);
criterion_main!(benches);

//! The corrector on transfers whose answer is known: exact Lambert arcs between Earth and
//! Mars, perturbed, must come back to the Lambert solution.

use super::*;
use crate::constants::MU_SUN_KM3_S2;
use crate::kepler;
use crate::lambert::{self, Direction};
use crate::metrics::{self, DEFAULT_RK, TrajectoryView};
use crate::state::PlanarState;
use proptest::prelude::*;
use std::vec;
use std::vec::Vec;

const SUN: TwoBody = TwoBody { mu: MU_SUN_KM3_S2 };

/// An exact `n`-node transfer from Earth at `depart` (MJD2000) to Mars `tof_days` later, on
/// the zero-revolution prograde Lambert arc; returns it and the Lambert departure velocity.
fn lambert_transfer(depart: f64, tof_days: f64, n: usize) -> (Vec<f64>, Vec2) {
    let r1 = ephemeris::position_planar_km(Body::Earth, depart).unwrap();
    let r2 = ephemeris::position_planar_km(Body::Mars, depart + tof_days).unwrap();
    let tof = tof_days * DAY_S;
    let sol = lambert::solve(r1, r2, tof, MU_SUN_KM3_S2, Direction::Prograde).unwrap();
    let start = PlanarState { r: r1, v: sol.v1 };
    let mut traj = vec![0.0; 5 * n];
    for k in 0..n {
        let t = tof * k as f64 / (n - 1) as f64;
        let s = kepler::propagate(&start, t, MU_SUN_KM3_S2).unwrap();
        for (row, v) in [t, s.r.x, s.r.y, s.v.x, s.v.y].into_iter().enumerate() {
            traj[row * n + k] = v;
        }
    }
    (traj, sol.v1)
}

use crate::state::Vec2;

/// The corrector tests' generator: xorshift64 (state must be non-zero), uniform in [-1, 1).
pub(super) fn xorshift_pm1(s: &mut u64) -> f64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    (*s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Deterministic perturbation: positions by up to `dr` km and velocities by up to `dv` km/s
/// on every node except the fixed end positions.
fn perturb(traj: &mut [f64], n: usize, dr: f64, dv: f64, seed: u64) {
    let mut s = seed | 1;
    let mut next = || xorshift_pm1(&mut s);
    for k in 0..n {
        for row in 1..5 {
            let is_end_position = row <= 2 && (k == 0 || k == n - 1);
            if !is_end_position {
                traj[row * n + k] += next() * if row <= 2 { dr } else { dv };
            }
        }
    }
}

fn scaled_dv(a: Vec2, b: Vec2) -> f64 {
    (a - b).norm() / DRN_VELOCITY_SCALE_KM_S
}

#[test]
fn workspace_for_64_nodes() {
    assert_eq!(unknowns(64), 252);
    assert_eq!(workspace_len(64), 252 * 16 + 252 + 256);
    assert_eq!(workspace_len(64), 4540);
}

#[test]
fn the_defects_are_the_metrics_drn() {
    let n = 16;
    let (mut traj, _) = lambert_transfer(2000.0, 200.0, n);
    perturb(&mut traj, n, 2e5, 0.2, 3);
    let mut d = vec![0.0; unknowns(n)];
    let ours = defects(&SUN, &Settings::default(), &traj, n, &mut d).unwrap();
    let theirs = metrics::drn(&TrajectoryView::new(&traj, n).unwrap(), &DEFAULT_RK).unwrap();
    assert!((ours - theirs).abs() <= 1e-13 * theirs, "{ours} vs {theirs}");
}

#[test]
fn a_perturbed_lambert_arc_converges_back_to_lambert() {
    let n = 64;
    let (exact, v1) = lambert_transfer(1950.0, 190.0, n);
    let mut traj = exact.clone();
    // About 1e-3 AU and 0.3 km/s: a DRN of order 1e-2, like a generated guess.
    perturb(&mut traj, n, 1.5e5, 0.3, 11);
    let mut work = vec![0.0; workspace_len(n)];
    let out = refine(
        &SUN,
        &mut traj,
        n,
        Boundary::KeepEndpoints,
        &Settings::default(),
        &mut work,
    )
    .unwrap();
    std::eprintln!("{out:?}");
    assert!(out.initial_drn > 1e-3, "{out:?}");
    assert!(
        out.drn <= 1e-10 && out.iterations >= 2 && out.iterations <= 10,
        "{out:?}"
    );
    let check = metrics::drn(&TrajectoryView::new(&traj, n).unwrap(), &DEFAULT_RK).unwrap();
    assert!(check <= 1e-10, "metrics DRN {check}");
    // The converged transfer is the Lambert arc of the same boundary conditions.
    let v0 = Vec2::new(traj[3 * n], traj[4 * n]);
    assert!(scaled_dv(v0, v1) <= 1e-6, "dv1 {}", scaled_dv(v0, v1));
    for k in 0..n {
        for row in 1..5 {
            let scale = if row <= 2 {
                DRN_POSITION_SCALE_KM
            } else {
                DRN_VELOCITY_SCALE_KM_S
            };
            let e = (traj[row * n + k] - exact[row * n + k]).abs() / scale;
            assert!(e <= 1e-6, "node {k} row {row}: {e}");
        }
    }
}

#[test]
fn ephemeris_boundary_moves_the_ends_to_the_planets() {
    let n = 32;
    // The guess is the transfer of another date and time of flight.
    let (mut traj, _) = lambert_transfer(1960.0, 200.0, n);
    let (depart, tof_days) = (1975.0, 210.0);
    let (_, v1) = lambert_transfer(depart, tof_days, n);
    let mut work = vec![0.0; workspace_len(n)];
    let boundary = Boundary::Ephemeris {
        depart_mjd2000: depart,
        tof_s: tof_days * DAY_S,
    };
    let out = refine(&SUN, &mut traj, n, boundary, &Settings::default(), &mut work).unwrap();
    assert!(out.drn <= 1e-10, "{out:?}");
    assert_eq!(traj[n - 1], tof_days * DAY_S);
    let earth = ephemeris::position_planar_km(Body::Earth, depart).unwrap();
    assert_eq!((traj[n], traj[2 * n]), (earth.x, earth.y));
    let v0 = Vec2::new(traj[3 * n], traj[4 * n]);
    assert!(scaled_dv(v0, v1) <= 1e-6, "dv1 {}", scaled_dv(v0, v1));
}

#[test]
fn bad_guesses_are_typed_errors() {
    let n = 8;
    let (good, _) = lambert_transfer(2000.0, 200.0, n);
    let mut work = vec![0.0; workspace_len(n)];
    let s = Settings::default();
    let run = |traj: &mut Vec<f64>, work: &mut [f64], b: Boundary, s: &Settings| refine(&SUN, traj, n, b, s, work);
    let mut t = good.clone();
    t[2 * n + 3] = f64::NAN;
    assert_eq!(
        run(&mut t, &mut work, Boundary::KeepEndpoints, &s),
        Err(CorrectorError::NonFinite)
    );
    let mut t = good.clone();
    t[4] = t[3];
    assert_eq!(
        run(&mut t, &mut work, Boundary::KeepEndpoints, &s),
        Err(CorrectorError::NonIncreasingTimes { node: 4 })
    );
    let mut t = good.clone();
    t[n + 2] = 0.0;
    t[2 * n + 2] = 0.0;
    assert_eq!(
        run(&mut t, &mut work, Boundary::KeepEndpoints, &s),
        Err(CorrectorError::ZeroRadius { node: 2 })
    );
    let mut t = good.clone();
    assert_eq!(
        refine(&SUN, &mut t, n, Boundary::KeepEndpoints, &s, &mut work[..10]),
        Err(CorrectorError::WorkspaceTooSmall {
            needed: workspace_len(n),
            got: 10
        })
    );
    assert_eq!(
        refine(&SUN, &mut t[..9], n, Boundary::KeepEndpoints, &s, &mut work),
        Err(CorrectorError::BadShape)
    );
    let bad_tof = Boundary::Ephemeris {
        depart_mjd2000: 2000.0,
        tof_s: -1.0,
    };
    assert!(matches!(
        run(&mut t, &mut work, bad_tof, &s),
        Err(CorrectorError::BadBoundary(_))
    ));
    let far = Boundary::Ephemeris {
        depart_mjd2000: 1e7,
        tof_s: 1e7,
    };
    assert!(matches!(
        run(&mut t, &mut work, far, &s),
        Err(CorrectorError::Ephemeris(_))
    ));
}

#[test]
fn the_iteration_cap_returns_the_best_iterate() {
    let n = 32;
    let (mut traj, _) = lambert_transfer(1950.0, 190.0, n);
    perturb(&mut traj, n, 3e6, 1.0, 5);
    let mut work = vec![0.0; workspace_len(n)];
    let mut d = vec![0.0; unknowns(n)];
    let before = defects(&SUN, &Settings::default(), &traj, n, &mut d).unwrap();
    let one = Settings {
        max_iterations: 1,
        ..Settings::default()
    };
    match refine(&SUN, &mut traj, n, Boundary::KeepEndpoints, &one, &mut work) {
        Err(CorrectorError::NotConverged { iterations: 1, drn }) => {
            let now = metrics::drn(&TrajectoryView::new(&traj, n).unwrap(), &DEFAULT_RK).unwrap();
            assert!(
                drn < before && (now - drn).abs() <= 1e-12 * drn,
                "{before} -> {drn} (buffer {now})"
            );
        }
        other => panic!("{other:?}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Transfers across the 2005 window's dates and times of flight, perturbed by up to
    /// 1e-3 AU and 0.3 km/s, all converge to their Lambert arcs.
    #[test]
    fn perturbed_window_transfers_converge(
        depart in 1827.0f64..2192.0,
        tof_days in 120.0f64..270.0,
        seed in any::<u64>(),
        n in prop::sample::select(vec![16usize, 32, 64]),
    ) {
        let (mut traj, v1) = lambert_transfer(depart, tof_days, n);
        perturb(&mut traj, n, 1.5e5, 0.3, seed);
        let mut work = vec![0.0; workspace_len(n)];
        let out = refine(&SUN, &mut traj, n, Boundary::KeepEndpoints, &Settings::default(), &mut work);
        let out = out.map_err(|e| TestCaseError::fail(std::format!("{e}")))?;
        prop_assert!(out.drn <= 1e-10);
        let v0 = Vec2::new(traj[3 * n], traj[4 * n]);
        prop_assert!(scaled_dv(v0, v1) <= 1e-6, "dv1 {}", scaled_dv(v0, v1));
    }
}

#[test]
fn node_times_become_uniform_over_the_time_of_flight() {
    let n = 4;
    let mut traj = [10.0, 35.0, 30.0, 40.0, 1.0, 2.0, 3.0, 4.0];
    assert!(uniform_node_times(&mut traj, n));
    assert_eq!(traj[..4], [10.0, 20.0, 30.0, 40.0]);
    assert_eq!(traj[4..], [1.0, 2.0, 3.0, 4.0], "only the time row changes");
    // A last time that is not after the first is left for the corrector to refuse.
    let mut backwards = [5.0, 4.0, 3.0, 2.0];
    assert!(!uniform_node_times(&mut backwards, n));
    assert_eq!(backwards, [5.0, 4.0, 3.0, 2.0]);
    assert!(!uniform_node_times(&mut [], 4));
}

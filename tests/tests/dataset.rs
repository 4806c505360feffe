//! The paper's dataset, end to end: grid, exclusion band, exact arcs, ranges, and the
//! departure velocities against pykep's Lambert solutions.

use std::collections::HashMap;
use std::time::Instant;

use traj_core::metrics::{DEFAULT_RK, Propagator, TrajectoryView, drn};
use traj_host::dataset::{DatasetConfig, T_MAX_S, generate};
use traj_tests::oracle_csv;

#[test]
fn sixty_four_nodes_reproduce_the_paper_set() {
    let cfg = DatasetConfig::paper(64);
    let started = Instant::now();
    let ds = generate(&cfg).unwrap();
    println!("64-node dataset generated in {:.2} s", started.elapsed().as_secs_f64());
    assert_eq!(ds.count(), 26_019);
    assert_eq!(ds.excluded, 1_797);
    assert_eq!(ds.train.len() + ds.test.len(), 26_019);
    assert_eq!(ds.test.len(), 2_602);

    // Every arc is exact: the Kepler DRN is rounding only, and the onboard RK agrees.
    let (mut worst_kepler, mut worst_rk) = (0.0_f64, 0.0_f64);
    for i in 0..ds.count() {
        let view = TrajectoryView::new(ds.trajectory(i), 64).unwrap();
        worst_kepler = worst_kepler.max(drn(&view, &Propagator::Kepler).unwrap());
        worst_rk = worst_rk.max(drn(&view, &DEFAULT_RK).unwrap());
    }
    println!("max DRN: Kepler {worst_kepler:.2e}, RK8 x2 {worst_rk:.2e}");
    assert!(worst_kepler <= 1e-12, "{worst_kepler}");
    assert!(worst_rk <= 1e-10, "{worst_rk}");

    // Ranges as the paper gives them (4-5 significant digits).
    let expect = [
        (-2.7294e8, 2.0838e8),
        (-2.0241e8, 2.3568e8),
        (-29.93, 41.65),
        (-50.13, 33.45),
    ];
    for (row, (lo, hi)) in expect.iter().enumerate() {
        let r = ds.ranges[row + 1];
        let tol = 6e-4 * (hi - lo);
        assert!(
            (r.min - lo).abs() < tol && (r.max - hi).abs() < tol,
            "row {}: {:?}",
            row + 1,
            r
        );
    }
    assert_eq!(ds.ranges[0].min, 0.0);
    assert_eq!(ds.ranges[0].max, T_MAX_S);

    // Departure velocities against pykep's Lambert (m/s) for the same grid rows.
    let grid = oracle_csv("pykep_earth_mars_grid.csv");
    let mut pykep: HashMap<(i64, i64), (f64, f64)> = HashMap::new();
    for row in &grid.rows {
        let key = (grid.num(row, "dep_mjd2000") as i64, grid.num(row, "tof_days") as i64);
        pykep.insert(key, (grid.num(row, "v1x_m_s"), grid.num(row, "v1y_m_s")));
    }
    let mut worst_dv = 0.0_f64;
    for (i, p) in ds.problems.iter().enumerate() {
        let (vx, vy) = pykep[&(p.departure_mjd2000 as i64, p.tof_days as i64)];
        let traj = ds.trajectory(i);
        let (ours_x, ours_y) = (traj[3 * 64] * 1000.0, traj[4 * 64] * 1000.0);
        worst_dv = worst_dv.max(((ours_x - vx).powi(2) + (ours_y - vy).powi(2)).sqrt());
    }
    // The ephemeris positions differ by ~10 m (pykep 3's AU); measured max 3.1e-6 m/s.
    println!("max |v1 - v1_pykep| = {worst_dv:.2e} m/s");
    assert!(worst_dv < 1e-4, "{worst_dv}");

    // The scaled image is in [0, 1] with a zero sixth row.
    let img = ds.scaled();
    assert_eq!(img.len(), 26_019 * 6 * 64);
    assert!(img.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(img.chunks(6 * 64).all(|c| c[5 * 64..].iter().all(|v| *v == 0.0)));
}

#[test]
fn other_node_counts_have_the_same_transfers() {
    // A slice of the grid (every departure, every 25th time of flight: 4 of 76) keeps the
    // 1,024-node set at tens of megabytes; the whole one is a gigabyte. The grid's problems
    // do not depend on the node count, and the full grid's count is checked at 64 nodes above.
    let slice = |n: usize| {
        let mut cfg = DatasetConfig::paper(n);
        cfg.tof_days = cfg.tof_days.iter().copied().step_by(25).collect();
        cfg
    };
    assert_eq!(slice(64).tof_days, [120.0, 170.0, 220.0, 270.0]);
    let reference = generate(&slice(64)).unwrap();
    assert!(reference.count() > 1_300, "{}", reference.count());
    for n in [16, 256, 1024] {
        let ds = generate(&slice(n)).unwrap();
        assert_eq!(ds.count(), reference.count(), "{n}");
        for (i, (p, q)) in ds.problems.iter().zip(&reference.problems).enumerate() {
            assert_eq!(
                (p.departure_mjd2000, p.tof_days),
                (q.departure_mjd2000, q.tof_days),
                "{n} nodes, transfer {i}"
            );
            // The same first node (Earth and the Lambert velocity) at every resolution.
            let (a, b) = (ds.trajectory(i), reference.trajectory(i));
            for row in 0..5 {
                assert_eq!(a[row * n], b[row * 64], "{n} nodes, transfer {i}, row {row}");
            }
        }
        // A spread-out subset: the arcs are exact at every resolution.
        for i in (0..ds.count()).step_by(7) {
            let view = TrajectoryView::new(ds.trajectory(i), n).unwrap();
            let d = drn(&view, &Propagator::Kepler).unwrap();
            assert!(d <= 1e-12, "{n} nodes, transfer {i}: {d}");
        }
    }
}

//! `traj_core::lambert` against pykep 3.0.1 on the reference dataset's full departure/TOF grid
//! (`tests/data/pykep_earth_mars_grid.csv`, 27,816 rows: 366 daily departures in 2005 x 76
//! times of flight, zero-revolution prograde, metres, `mu = 1.32712440018e20 m^3/s^2`).

use traj_core::constants::{DAY_S, DEG_PER_RAD, MU_SUN_M3_S2};
use traj_core::lambert::{self, Direction};
use traj_core::{PlanarState, Vec2, kepler};

/// Relative velocity agreement with pykep, max over both ends, `|v - v_pykep| / |v_pykep|`.
///
/// Measured (x86-64, release): 1.92e-11 overall (line 14733, a 179.998-degree transfer) and
/// 7.6e-15 outside [175, 185] deg. The gap near 180 degrees is pykep's: it forms
/// `lambda = sqrt(1 - c/s)`, which cancels as `c -> s`, while we form `lambda^2` from
/// `|r1 x r2|^2`; propagating both arcs exactly shows ours lands on r2 to 3e-15 (relative) and
/// pykep's misses by up to 6e-11 (asserted below).
const VELOCITY_REL_TOL: f64 = 1e-10;
/// As [`VELOCITY_REL_TOL`], for rows outside [175, 185] deg (max seen 7.6e-15).
const VELOCITY_REL_TOL_OUTSIDE_BAND: f64 = 1e-13;
/// Our r2 miss after exact propagation where we and pykep differ by more than 1e-13
/// (max seen 3.1e-15).
const MISS_REL_TOL: f64 = 1e-13;
/// pykep's angle column against [`lambert::transfer_angle_rad`] in degrees (max seen 8.5e-14).
const ANGLE_TOL_DEG: f64 = 1e-12;

struct Row {
    line: usize,
    tof_s: f64,
    r1: Vec2,
    r2: Vec2,
    angle_deg: f64,
    v1: Vec2,
    v2: Vec2,
}

fn load() -> Vec<Row> {
    let path = traj_tests::oracle_path("pykep_earth_mars_grid.csv");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read the pykep oracle {} ({e})", path.display()));
    let mut lines = text.lines().enumerate();
    let (_, header) = lines.next().expect("oracle CSV is empty");
    assert_eq!(
        header.trim(),
        "dep_mjd2000,tof_days,r1x_m,r1y_m,r2x_m,r2y_m,angle_deg,v1x_m_s,v1y_m_s,v2x_m_s,v2y_m_s",
        "unexpected oracle columns"
    );
    lines
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let f: Vec<f64> = l
                .split(',')
                .map(|v| {
                    v.trim()
                        .parse()
                        .unwrap_or_else(|e| panic!("line {}: {v:?}: {e}", i + 1))
                })
                .collect();
            assert_eq!(f.len(), 11, "line {}: expected 11 fields", i + 1);
            Row {
                line: i + 1,
                tof_s: f[1] * DAY_S,
                r1: Vec2::new(f[2], f[3]),
                r2: Vec2::new(f[4], f[5]),
                angle_deg: f[6],
                v1: Vec2::new(f[7], f[8]),
                v2: Vec2::new(f[9], f[10]),
            }
        })
        .collect()
}

#[test]
fn lambert_matches_pykep_on_the_whole_grid() {
    let rows = load();
    assert_eq!(rows.len(), 27_816, "the grid is 366 departures x 76 times of flight");

    let mut max_err = 0.0_f64;
    let mut worst_line = 0;
    let mut max_err_outside_band = 0.0_f64;
    let mut max_angle_err = 0.0_f64;
    let mut in_band = 0;
    let mut iteration_histogram = [0usize; 8];
    // Where we and pykep differ by more than rounding, which arc lands closer on r2?
    let (mut our_worst_miss, mut pykep_worst_miss) = (0.0_f64, 0.0_f64);
    for row in &rows {
        let sol = lambert::solve(row.r1, row.r2, row.tof_s, MU_SUN_M3_S2, Direction::Prograde)
            .unwrap_or_else(|e| panic!("line {}: {e}", row.line));
        let e1 = (sol.v1 - row.v1).norm() / row.v1.norm();
        let e2 = (sol.v2 - row.v2).norm() / row.v2.norm();
        let err = e1.max(e2);
        if err > max_err {
            max_err = err;
            worst_line = row.line;
        }
        iteration_histogram[(sol.iterations as usize).min(7)] += 1;
        if err > 1e-13 {
            let miss = |v1: Vec2| {
                let end =
                    kepler::propagate(&PlanarState { r: row.r1, v: v1 }, row.tof_s, MU_SUN_M3_S2).expect("propagation");
                (end.r - row.r2).norm() / row.r2.norm()
            };
            our_worst_miss = our_worst_miss.max(miss(sol.v1));
            pykep_worst_miss = pykep_worst_miss.max(miss(row.v1));
        }

        let angle = lambert::transfer_angle_rad(row.r1, row.r2, Direction::Prograde) * DEG_PER_RAD;
        max_angle_err = max_angle_err.max((angle - row.angle_deg).abs());
        if (175.0..=185.0).contains(&angle) {
            in_band += 1;
        } else {
            max_err_outside_band = max_err_outside_band.max(err);
        }
    }
    println!(
        "max relative velocity error {max_err:.3e} (line {worst_line}), outside [175, 185] deg \
         {max_err_outside_band:.3e}; max angle error {max_angle_err:.3e} deg; \
         iterations histogram {iteration_histogram:?}; where they differ by > 1e-13, the worst \
         relative miss of r2 after exact propagation: ours {our_worst_miss:.3e}, pykep's \
         {pykep_worst_miss:.3e}"
    );
    assert!(
        max_err <= VELOCITY_REL_TOL,
        "max relative velocity error {max_err:e} at line {worst_line}"
    );
    assert!(
        max_err_outside_band <= VELOCITY_REL_TOL_OUTSIDE_BAND,
        "max relative velocity error outside [175, 185] deg {max_err_outside_band:e}"
    );
    assert!(our_worst_miss <= MISS_REL_TOL, "our worst r2 miss {our_worst_miss:e}");
    assert!(our_worst_miss <= pykep_worst_miss, "pykep's arcs land closer than ours");
    assert!(
        iteration_histogram[3..].iter().all(|&n| n == 0),
        "more than 2 iterations: {iteration_histogram:?}"
    );
    assert!(max_angle_err <= ANGLE_TOL_DEG, "max angle error {max_angle_err:e} deg");
    assert_eq!(in_band, 1_797, "rows with a prograde transfer angle in [175, 185] deg");
    assert_eq!(rows.len() - in_band, 26_019);
}

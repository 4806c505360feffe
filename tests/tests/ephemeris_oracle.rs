//! traj-core's ephemeris against pykep 3.0.1's `jpl_lp` (tests/data).
//!
//! pykep 3 uses AU = 149597870700 m where we (and pykep 2, and the paper) use
//! 149597870691 m: about 10 m of the difference at 1 AU and 14 m at Mars comes from that
//! alone. The issue asks for better than 100 m.

use traj_core::ephemeris::{self, Body};
use traj_tests::oracle_csv;

const AU_OURS: f64 = traj_core::constants::AU_EPHEMERIS_M;
const AU_PYKEP3: f64 = 149_597_870_700.0;

#[test]
fn positions_and_velocities_match_pykep() {
    let table = oracle_csv("pykep_ephemeris.csv");
    assert_eq!(table.rows.len(), 60);
    let (mut max_r, mut max_v, mut max_r_rescaled) = (0.0_f64, 0.0_f64, 0.0_f64);
    for row in &table.rows {
        let body = match table.text(row, "body") {
            "earth" => Body::Earth,
            "mars" => Body::Mars,
            other => panic!("unknown body {other}"),
        };
        let s = ephemeris::state(body, table.num(row, "mjd2000")).unwrap();
        let r = [table.num(row, "x_m"), table.num(row, "y_m"), table.num(row, "z_m")];
        let v = [
            table.num(row, "vx_m_s"),
            table.num(row, "vy_m_s"),
            table.num(row, "vz_m_s"),
        ];
        let dr = ((s.r_m.x - r[0]).powi(2) + (s.r_m.y - r[1]).powi(2) + (s.r_m.z - r[2]).powi(2)).sqrt();
        let dv = ((s.v_m_s.x - v[0]).powi(2) + (s.v_m_s.y - v[1]).powi(2) + (s.v_m_s.z - v[2]).powi(2)).sqrt();
        max_r = max_r.max(dr);
        max_v = max_v.max(dv);
        // With pykep's positions rescaled to our AU, what is left is rounding.
        let k = AU_OURS / AU_PYKEP3;
        let dr_au = ((s.r_m.x - k * r[0]).powi(2) + (s.r_m.y - k * r[1]).powi(2) + (s.r_m.z - k * r[2]).powi(2)).sqrt();
        max_r_rescaled = max_r_rescaled.max(dr_au);
    }
    println!(
        "ephemeris vs pykep: max |dr| = {max_r:.3} m ({max_r_rescaled:.2e} m after the AU rescale), max |dv| = {max_v:.3e} m/s"
    );
    assert!(max_r_rescaled < 0.01, "after the AU rescale: {max_r_rescaled} m");
    assert!(max_r < 100.0, "max position difference {max_r} m");
    // 1e-3 m/s: the mu and AU differences give ~1e-5 m/s.
    assert!(max_v < 1e-3, "max velocity difference {max_v} m/s");
}

#[test]
fn grid_endpoints_match_pykep() {
    // Every departure (Earth) and arrival (Mars) position of the dataset grid, z dropped.
    let table = oracle_csv("pykep_earth_mars_grid.csv");
    assert_eq!(table.rows.len(), 27_816);
    let mut max_r = 0.0_f64;
    for row in &table.rows {
        let dep = table.num(row, "dep_mjd2000");
        let arr = dep + table.num(row, "tof_days");
        let e = ephemeris::state(Body::Earth, dep).unwrap().planar_m().r;
        let m = ephemeris::state(Body::Mars, arr).unwrap().planar_m().r;
        let de = ((e.x - table.num(row, "r1x_m")).powi(2) + (e.y - table.num(row, "r1y_m")).powi(2)).sqrt();
        let dm = ((m.x - table.num(row, "r2x_m")).powi(2) + (m.y - table.num(row, "r2y_m")).powi(2)).sqrt();
        max_r = max_r.max(de).max(dm);
    }
    println!("grid endpoints vs pykep: max |dr| = {max_r:.3} m");
    assert!(max_r < 100.0, "max position difference {max_r} m");
}

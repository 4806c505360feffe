//! The corrector on arbitrary guesses: 2 to 9 nodes of arbitrary f64 values, either boundary
//! (the ephemeris one with an arbitrary epoch and time of flight), at most 4 Newton
//! iterations. It returns a typed error or a converged transfer, never panics, and never
//! loops forever (libFuzzer's `-timeout` catches a hang).
#![no_main]

use libfuzzer_sys::fuzz_target;
use traj_core::constants::MU_SUN_KM3_S2;
use traj_core::corrector::{self, Boundary, Settings, TwoBody};

fuzz_target!(|data: &[u8]| {
    let Some((&shape, rest)) = data.split_first() else { return };
    let n = 2 + usize::from(shape % 8);
    let mut f = rest.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()));
    let mut traj: Vec<f64> = (0..5 * n).map(|_| f.next().unwrap_or(0.0)).collect();
    let boundary = if shape & 0x80 != 0 {
        Boundary::Ephemeris { depart_mjd2000: f.next().unwrap_or(2053.0), tof_s: f.next().unwrap_or(1.7e7) }
    } else {
        Boundary::KeepEndpoints
    };
    let settings = Settings { max_iterations: 4, ..Settings::default() };
    let mut work = vec![0.0; corrector::workspace_len(n)];
    if let Ok(o) = corrector::refine(&TwoBody { mu: MU_SUN_KM3_S2 }, &mut traj, n, boundary, &settings, &mut work) {
        assert!(o.drn <= settings.tolerance_drn, "{o:?}");
        assert!(traj.iter().all(|v| v.is_finite()));
    }
});

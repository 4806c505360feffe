//! The Lambert solver and the Kepler propagator on arbitrary f64 inputs (NaN, infinities,
//! zero, subnormal and huge values included): each returns a typed error or a finite answer,
//! never panics and never hangs (libFuzzer's `-timeout` catches a hang).
#![no_main]

use libfuzzer_sys::fuzz_target;
use traj_core::lambert::{self, Direction};
use traj_core::{PlanarState, Vec2, kepler};

fuzz_target!(|data: &[u8]| {
    let mut f = data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()));
    let mut next = || f.next().unwrap_or(1.0);
    let (r1, r2) = (Vec2::new(next(), next()), Vec2::new(next(), next()));
    let (tof_s, mu) = (next(), next());
    let direction = if next().is_sign_negative() { Direction::Retrograde } else { Direction::Prograde };
    if let Ok(s) = lambert::solve(r1, r2, tof_s, mu, direction) {
        assert!(s.v1.iter().chain(s.v2.iter()).all(|v| v.is_finite()), "{s:?}");
    }
    let state = PlanarState { r: r1, v: Vec2::new(next(), next()) };
    if let Ok(out) = kepler::propagate(&state, tof_s, mu) {
        assert!(out.r.iter().chain(out.v.iter()).all(|v| v.is_finite()), "{out:?}");
    }
});

//! The low-thrust mode's request (the `low-thrust` feature): pykep's case A, the stored costate
//! guess it is solved from and the solver's options.
//!
//! This file depends on nothing but `traj-core`, so the host test
//! (`tests/tests/firmware_low_thrust.rs`) includes it with `#[path]` and solves exactly what the
//! firmware solves: one definition, no copy to drift.

use traj_core::lowthrust::{Problem, SolveOptions};

/// pykep's case A ([`Problem::PYKEP_CASE_A`], the same states as
/// `tests/data/low_thrust/case_a.json`): a minimum-fuel rendezvous in 250 days, fixed final
/// state, m0 1500 kg, T 0.6 N, Isp 3000 s, pykep's `mu` and `g0`.
pub fn case_a() -> Problem {
    Problem::PYKEP_CASE_A
}

/// The relative perturbation of the stored guess: component `k` of pykep's converged decision
/// vector is multiplied by `1 + PERTURBATION * (-1)^k` (see [`GUESS_BITS`]).
pub const PERTURBATION: f64 = 0.01;

/// The stored costate guess `[lambda_r (3), lambda_v (3), lambda_m, lambda0, 0]`
/// (non-dimensional; the 9th entry, the free final time, is unused for a fixed-time problem),
/// as IEEE 754 bit patterns. It is NOT the solution: it is pykep 3.0.1's converged case-A
/// vector at eps 1e-5 (`"x"` in `tests/data/low_thrust/case_a.json`, final mass
/// 1259.9008822030 kg) with component `k` multiplied by `1 + 0.01 (-1)^k` and renormalised to
/// unit length (the sum of squares in order, one square root; the host test
/// `tests/tests/firmware_low_thrust.rs` recomputes it from the JSON and checks these bits).
/// From it `solve_from` converges directly at the final smoothing (`eps_start = eps_final =
/// 1e-5`, [`options`]) in 3 Newton iterations (4 propagations).
///
/// In decimal: -0.028612476637986734, -0.1210989230653392, -0.17415237264543468,
/// 0.042970286474067004, -0.03438395207131404, 0.6289226590450099, 0.13652971175539738,
/// 0.7327854755541064.
pub const GUESS_BITS: [u64; 8] = [
    0xbf9d_4c96_cdab_be05,
    0xbfbf_0056_ca25_7de0,
    0xbfc6_4a9f_fc84_379b,
    0x3fa6_0033_8e36_3474,
    0xbfa1_9ac5_fb4e_9add,
    0x3fe4_2022_6989_f940,
    0x3fc1_79ce_3b75_fb87,
    0x3fe7_72fa_868f_a363,
];

/// [`GUESS_BITS`] as the solver's start vector (9 entries, the last 0).
pub fn guess() -> [f64; 9] {
    let mut x = [0.0; 9];
    for (v, &b) in x.iter_mut().zip(GUESS_BITS.iter()) {
        *v = f64::from_bits(b);
    }
    x
}

/// The solver's options: `SolveOptions::default()` (residual 1e-9, DOP853 at its default
/// tolerances, 80 propagations per level) starting at the final smoothing, `eps_start =
/// eps_final = 1e-5`: the guess is close enough to need no continuation.
pub fn options() -> SolveOptions {
    let d = SolveOptions::default();
    SolveOptions {
        eps_start: d.eps_final,
        ..d
    }
}

//! Refinement on the host: traj-core's corrector (`traj_core::corrector`) run over many
//! guesses on several threads, the baseline guesses it is compared with, and the check
//! against the Lambert solution of the same boundary conditions.
//!
//! Baselines, each built from the boundary conditions alone (first and last positions
//! `r1`, `r2` in km and the node times `t_k` in s, `T = t_{n-1} - t_0`, `s = (t - t_0)/T`):
//! - straight line: `r(s) = r1 + s (r2 - r1)`, `v = (r2 - r1) / T`;
//! - polar: radius and angle linear in time, the angle sweeping prograde from `theta1` to
//!   `theta2` (`0 < dtheta <= 2 pi`), `v = (dr/dt) e_r + r (dtheta/dt) e_theta`;
//! - nearest dataset transfer: the training transfer whose first and last positions (AU) and
//!   time of flight (in units of 270 days) are nearest in the Euclidean sense, its nodes put on
//!   the guess's times (same relative spacing: the dataset's nodes are uniform in time) and
//!   its end positions replaced by `r1`, `r2`.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use traj_core::constants::{DAY_S, DRN_POSITION_SCALE_KM, DRN_VELOCITY_SCALE_KM_S, MU_SUN_KM3_S2};
use traj_core::corrector::{self, Boundary, Settings, TwoBody};
use traj_core::lambert::{self, Direction};
use traj_core::state::Vec2;

use crate::evaluate::Reference;
use crate::interrupt::Interrupted;

/// Where a guess comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GuessKind {
    /// The diffusion model's sample.
    Diffusion,
    /// Straight line between the end positions.
    StraightLine,
    /// Radius and angle linear in time.
    Polar,
    /// The nearest training transfer.
    NearestDataset,
}

impl GuessKind {
    /// Name in tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            GuessKind::Diffusion => "diffusion",
            GuessKind::StraightLine => "straight_line",
            GuessKind::Polar => "polar",
            GuessKind::NearestDataset => "nearest_dataset",
        }
    }
}

/// The boundary conditions of one guess: node times (s) and end positions (km).
#[derive(Clone, Debug, PartialEq)]
pub struct Ends {
    /// Node times, s (strictly increasing).
    pub times_s: Vec<f64>,
    /// First position, km.
    pub r1: Vec2,
    /// Last position, km.
    pub r2: Vec2,
}

impl Ends {
    /// The boundary conditions `boundary` sets for the guess `traj` (`[5, n]`): for
    /// [`Boundary::KeepEndpoints`] the guess's own times and end positions, for
    /// [`Boundary::Ephemeris`] uniform times over the time of flight and the planets.
    ///
    /// Errors: a date outside the ephemeris (1800-2050).
    pub fn of(traj: &[f64], n: usize, boundary: Boundary) -> Result<Ends, traj_core::ephemeris::EphemerisError> {
        match boundary {
            Boundary::KeepEndpoints => Ok(Ends {
                times_s: traj[..n].to_vec(),
                r1: Vec2::new(traj[n], traj[2 * n]),
                r2: Vec2::new(traj[2 * n - 1], traj[3 * n - 1]),
            }),
            Boundary::Ephemeris { depart_mjd2000, tof_s } => {
                use traj_core::ephemeris::{Body, position_planar_km};
                let r1 = position_planar_km(Body::Earth, depart_mjd2000)?;
                let r2 = position_planar_km(Body::Mars, depart_mjd2000 + tof_s / DAY_S)?;
                let times_s = (0..n).map(|k| tof_s * k as f64 / (n - 1) as f64).collect();
                Ok(Ends { times_s, r1, r2 })
            }
        }
    }

    fn tof_s(&self) -> f64 {
        self.times_s[self.times_s.len() - 1] - self.times_s[0]
    }

    fn fraction(&self, k: usize) -> f64 {
        (self.times_s[k] - self.times_s[0]) / self.tof_s()
    }
}

fn write_node(traj: &mut [f64], n: usize, k: usize, t: f64, r: Vec2, v: Vec2) {
    for (row, value) in [t, r.x, r.y, v.x, v.y].into_iter().enumerate() {
        traj[row * n + k] = value;
    }
}

/// The straight-line guess `[5, n]`.
pub fn straight_line(ends: &Ends) -> Vec<f64> {
    let n = ends.times_s.len();
    let v = (ends.r2 - ends.r1) / ends.tof_s();
    let mut traj = vec![0.0; 5 * n];
    for k in 0..n {
        let s = ends.fraction(k);
        write_node(&mut traj, n, k, ends.times_s[k], ends.r1 + (ends.r2 - ends.r1) * s, v);
    }
    traj
}

/// The polar-interpolation guess `[5, n]` (prograde sweep; `traj_core::conditioning::polar_state`).
pub fn polar(ends: &Ends) -> Vec<f64> {
    let n = ends.times_s.len();
    let tof = ends.tof_s();
    let mut traj = vec![0.0; 5 * n];
    for k in 0..n {
        let state = traj_core::conditioning::polar_state(ends.r1, ends.r2, tof, ends.fraction(k));
        write_node(&mut traj, n, k, ends.times_s[k], state.r, state.v);
    }
    traj
}

/// The nearest training transfer of `reference` put on `ends` (module docs), `[5, n]`.
/// `None` when the reference has no training transfer or another node count.
pub fn nearest_dataset(reference: &Reference, ends: &Ends) -> Option<Vec<f64>> {
    let n = ends.times_s.len();
    if reference.nodes != n {
        return None;
    }
    let au = DRN_POSITION_SCALE_KM;
    let key = |r1: Vec2, r2: Vec2, tof_s: f64| [r1.x / au, r1.y / au, r2.x / au, r2.y / au, tof_s / (270.0 * DAY_S)];
    let want = key(ends.r1, ends.r2, ends.tof_s());
    let best = reference.train.iter().copied().min_by(|&a, &b| {
        let d = |i: usize| {
            let t = reference.trajectory(i);
            let k = key(
                Vec2::new(t[n], t[2 * n]),
                Vec2::new(t[2 * n - 1], t[3 * n - 1]),
                t[n - 1] - t[0],
            );
            k.iter().zip(&want).map(|(x, y)| (x - y) * (x - y)).sum::<f64>()
        };
        d(a).total_cmp(&d(b))
    })?;
    let mut traj = reference.trajectory(best).to_vec();
    traj[..n].copy_from_slice(&ends.times_s);
    let (v1, v2) = (
        Vec2::new(traj[3 * n], traj[4 * n]),
        Vec2::new(traj[4 * n - 1], traj[5 * n - 1]),
    );
    write_node(&mut traj, n, 0, ends.times_s[0], ends.r1, v1);
    write_node(&mut traj, n, n - 1, ends.times_s[n - 1], ends.r2, v2);
    Some(traj)
}

/// What one refinement did.
#[derive(Clone, Debug, PartialEq)]
pub struct Refined {
    /// Converged to the tolerance.
    pub converged: bool,
    /// Newton iterations.
    pub iterations: u32,
    /// DRN of the guess (boundary conditions applied).
    pub initial_drn: Option<f64>,
    /// DRN of the result or best iterate.
    pub drn: Option<f64>,
    /// The corrector's error, if any.
    pub error: Option<String>,
    /// Wall time, s.
    pub seconds: f64,
    /// Scaled `|v - v_Lambert|` at departure and arrival (max of the two), for converged
    /// results: the zero-revolution prograde Lambert arc of the same ends and time of flight.
    pub lambert_dv_scaled: Option<f64>,
}

/// Refines `traj` (`[5, n]`, replaced by the result or best iterate) under `boundary`.
pub fn refine_one(traj: &mut [f64], n: usize, boundary: Boundary, settings: &Settings) -> Refined {
    let mut work = vec![0.0; corrector::workspace_len(n)];
    let start = Instant::now();
    let result = corrector::refine(&TwoBody { mu: MU_SUN_KM3_S2 }, traj, n, boundary, settings, &mut work);
    let seconds = start.elapsed().as_secs_f64();
    let lambert_dv = |traj: &[f64]| -> Option<f64> {
        let (r1, r2) = (
            Vec2::new(traj[n], traj[2 * n]),
            Vec2::new(traj[2 * n - 1], traj[3 * n - 1]),
        );
        let sol = lambert::solve(r1, r2, traj[n - 1] - traj[0], MU_SUN_KM3_S2, Direction::Prograde).ok()?;
        let v1 = Vec2::new(traj[3 * n], traj[4 * n]);
        let v2 = Vec2::new(traj[4 * n - 1], traj[5 * n - 1]);
        Some((v1 - sol.v1).norm().max((v2 - sol.v2).norm()) / DRN_VELOCITY_SCALE_KM_S)
    };
    match result {
        Ok(o) => Refined {
            converged: true,
            iterations: o.iterations,
            initial_drn: Some(o.initial_drn),
            drn: Some(o.drn),
            error: None,
            seconds,
            lambert_dv_scaled: lambert_dv(traj),
        },
        Err(e) => {
            let (iterations, drn) = match e {
                corrector::CorrectorError::NotConverged { iterations, drn } => (iterations, Some(drn)),
                corrector::CorrectorError::Singular { iteration, drn } => (iteration, Some(drn)),
                _ => (0, None),
            };
            Refined {
                converged: false,
                iterations,
                initial_drn: None,
                drn,
                error: Some(e.to_string()),
                seconds,
                lambert_dv_scaled: None,
            }
        }
    }
}

/// Refines every `[5, n]` guess of `guesses` in place on `threads` threads; results in order.
/// `progress(done, count)` after each. On Ctrl-C ([`crate::interrupt`]) the threads stop
/// between guesses and the result is `Err(Interrupted)`.
pub fn refine_all(
    guesses: &mut [f64],
    n: usize,
    boundary: Boundary,
    settings: &Settings,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<Refined>, Interrupted> {
    let count = guesses.len() / (5 * n);
    let slots: Vec<Mutex<&mut [f64]>> = guesses.chunks_exact_mut(5 * n).map(Mutex::new).collect();
    let results: Vec<Mutex<Option<Refined>>> = (0..count).map(|_| Mutex::new(None)).collect();
    let (next, done) = (AtomicUsize::new(0), AtomicUsize::new(0));
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, count.max(1)) {
            s.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::Relaxed);
                    if j >= count || crate::interrupt::requested() {
                        return;
                    }
                    let mut slot = slots[j].lock().expect("one task per guess");
                    let r = refine_one(&mut slot, n, boundary, settings);
                    *results[j].lock().expect("one task per result") = Some(r);
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, count);
                }
            });
        }
    });
    crate::interrupt::check()?;
    Ok(results
        .into_iter()
        .map(|m| m.into_inner().ok().flatten().expect("every guess refined"))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ends() -> Ends {
        Ends {
            times_s: (0..5).map(|k| k as f64 * 1e6).collect(),
            r1: Vec2::new(1.5e8, 0.0),
            r2: Vec2::new(0.0, 2.2e8),
        }
    }

    #[test]
    fn baselines_meet_the_ends() {
        let e = ends();
        let n = 5;
        for traj in [straight_line(&e), polar(&e)] {
            assert_eq!((traj[n], traj[2 * n]), (e.r1.x, e.r1.y));
            assert!((traj[2 * n - 1] - e.r2.x).abs() < 1e-3 && (traj[3 * n - 1] - e.r2.y).abs() < 1e-3);
            assert_eq!(&traj[..n], e.times_s.as_slice());
        }
        // Polar: a quarter turn at constant angular rate, radius growing linearly.
        let p = polar(&e);
        let mid = Vec2::new(p[n + 2], p[2 * n + 2]);
        assert!((mid.norm() - 1.85e8).abs() < 1e-3);
        assert!((mid.y.atan2(mid.x) - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        // The velocity is the time derivative of the positions (central difference on a
        // fine grid over the same arc).
        let n = 401;
        let fine = Ends {
            times_s: (0..n).map(|k| k as f64 * 1e4).collect(),
            ..e
        };
        let p = polar(&fine);
        let k = 200;
        let dv = (Vec2::new(p[n + k + 1], p[2 * n + k + 1]) - Vec2::new(p[n + k - 1], p[2 * n + k - 1])) / 2e4;
        let v = Vec2::new(p[3 * n + k], p[4 * n + k]);
        assert!((dv - v).norm() / v.norm() < 1e-4, "{dv} vs {v}");
    }
}

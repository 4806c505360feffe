//! The low-thrust guess benchmark: held-out requests (departure dates and times of flight off
//! the dataset's grid, inside its window), each solved from a few guesses of each method with
//! the same solver and checks, against the best solution known for it.
//!
//! Methods:
//! - **random restarts**: pykep's random starts with the full smoothing continuation from
//!   `eps = 1` (the baseline of `traj_core::lowthrust::restarts`);
//! - **nearest neighbour**: the costates of the training transfers nearest in (departure, time
//!   of flight), a strong simple baseline;
//! - **the model**: guesses sampled from a low-thrust model (added by the caller through
//!   [`solve_warm`]).
//!
//! A warm guess (neighbour or model) is solved with the smoothing continuation from
//! [`WARM_EPS_START`].

use std::ops::ControlFlow;
use std::time::Instant;

use traj_core::lowthrust::restarts::better;
use traj_core::lowthrust::{Objective, Problem, Solution, SolveOptions, random_restarts, solve_from};
use traj_core::rng::SplitMix64;

use super::dataset::{Cell, GridSpec};

/// One held-out request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Request {
    /// Departure, days since 2000-01-01 (not on the dataset's grid).
    pub depart_mjd2000: f64,
    /// Time of flight, days (not on the grid).
    pub tof_days: f64,
}

/// Uniform in [0, 1) with 53 bits.
fn unit(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `count` requests drawn uniformly over the grid's window, each at least 0.1 day off the
/// grid's departures and 0.1 day off its times of flight (so none is a training cell).
pub fn draw_requests(spec: &GridSpec, count: usize, seed: u64) -> Vec<Request> {
    let mut rng = SplitMix64::new(seed ^ 0x4845_4c44_4f55_5421);
    let off = |v: f64, first: f64, step: f64| {
        let k = ((v - first) / step).round();
        (v - (first + k * step)).abs() >= 0.1
    };
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let d = spec.first_depart_mjd2000 + unit(&mut rng) * (spec.last_depart_mjd2000 - spec.first_depart_mjd2000);
        let t = spec.tof_min_days + unit(&mut rng) * (spec.tof_max_days - spec.tof_min_days);
        if off(d, spec.first_depart_mjd2000, spec.depart_step_days) && off(t, spec.tof_min_days, spec.tof_step_days) {
            out.push(Request {
                depart_mjd2000: d,
                tof_days: t,
            });
        }
    }
    out
}

/// What one method did on one request.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Guesses tried.
    pub guesses: u32,
    /// Guesses that gave a checked solution.
    pub converged: u32,
    /// The largest final mass among them, kg.
    pub best_kg: Option<f64>,
    /// Wall time of the solves (one thread), s.
    pub wall_s: f64,
    /// Propagations of the shooting problem over all guesses.
    pub propagations: u64,
    /// Newton iterations over all guesses.
    pub iterations: u64,
    /// The converged solution of the largest final mass.
    pub best: Option<Solution>,
}

impl Outcome {
    fn add(&mut self, s: &Solution) {
        self.guesses += 1;
        self.propagations += u64::from(s.propagations);
        self.iterations += u64::from(s.iterations);
        if s.converged {
            self.converged += 1;
            if self.best_kg.is_none_or(|b| s.m_final_kg > b) {
                self.best_kg = Some(s.m_final_kg);
                self.best = Some(*s);
            }
        }
    }
}

/// `count` random starts with the full continuation (seeded by `seed`).
pub fn solve_random(problem: &Problem, count: u32, seed: u64) -> Outcome {
    let start = Instant::now();
    let mut out = Outcome::default();
    // The problem was built from the ephemeris, so it is valid; a refusal counts as no guess.
    let _ = random_restarts(problem, count, seed, &SolveOptions::default(), |_, s| {
        out.add(s);
        ControlFlow::Continue(())
    });
    out.wall_s = start.elapsed().as_secs_f64();
    out
}

/// The smoothing a warm guess is solved from: the continuation's levels from `eps = 0.1` down
/// to `eps = 1e-5`. Measured on a converged solution perturbed by Gaussian noise
/// (`cargo run --release -p traj-host --example warm_start_radius`): from 0.1 every start
/// within 0.03 (per component of the unit decision vector) converges to the same optimum in
/// about 110 propagations; solved directly at 1e-5 fewer than half do, even within 0.001.
pub const WARM_EPS_START: f64 = 0.1;

/// Solves from each warm guess (decision vectors `[lambda_r, lambda_v, lambda_m, lambda0]`)
/// with the continuation from [`WARM_EPS_START`].
pub fn solve_warm(problem: &Problem, guesses: &[[f64; 8]]) -> Outcome {
    let start = Instant::now();
    let mut out = Outcome::default();
    let options = SolveOptions {
        eps_start: WARM_EPS_START,
        ..SolveOptions::default()
    };
    for g in guesses {
        let mut x = [0.0; 9];
        x[..8].copy_from_slice(g);
        if let Ok(s) = solve_from(problem, &x, &options) {
            out.add(&s);
        }
    }
    out.wall_s = start.elapsed().as_secs_f64();
    out
}

/// The best solution of `count` random starts, when any converges: the best known of a
/// request (the benchmark also counts every method's best).
pub fn best_of_random(problem: &Problem, count: u32, seed: u64) -> Option<Solution> {
    let mut best: Option<Solution> = None;
    let _ = random_restarts(problem, count, seed, &SolveOptions::default(), |_, s| {
        if s.converged && best.as_ref().is_none_or(|b| better(Objective::Fuel, s, b)) {
            best = Some(*s);
        }
        ControlFlow::Continue(())
    });
    best
}

/// The converged transfers of a dataset, for nearest-neighbour lookups.
#[derive(Clone, Debug, Default)]
pub struct NeighbourIndex {
    /// `(depart_mjd2000, tof_days)` of each transfer.
    pub requests: Vec<(f64, f64)>,
    /// Its decision vector.
    pub x: Vec<[f64; 8]>,
}

impl NeighbourIndex {
    /// The converged cells of a dataset.
    pub fn new(cells: &[Cell]) -> NeighbourIndex {
        let mut idx = NeighbourIndex::default();
        for c in cells.iter().filter(|c| c.converged) {
            if let Some(x) = c.x {
                idx.requests.push((c.depart_mjd2000, c.tof_days));
                idx.x.push(x);
            }
        }
        idx
    }

    /// The decision vectors of the `k` transfers nearest to `r` in days of departure and of
    /// time of flight (Euclidean, the two in the same unit), nearest first.
    pub fn nearest(&self, r: &Request, k: usize) -> Vec<[f64; 8]> {
        let mut order: Vec<(f64, usize)> = self
            .requests
            .iter()
            .enumerate()
            .map(|(i, (d, t))| ((d - r.depart_mjd2000).powi(2) + (t - r.tof_days).powi(2), i))
            .collect();
        let k = k.min(order.len());
        if k == 0 {
            return Vec::new();
        }
        order.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
        order.truncate(k);
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        order.into_iter().map(|(_, i)| self.x[i]).collect()
    }
}

/// The figures of one method over the feasible requests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// Feasible requests (some method or the best-known search found a solution).
    pub requests: usize,
    /// Requests where at least one guess converged.
    pub solved: usize,
    /// The median over requests of converged guesses / guesses.
    pub median_converged_fraction: f64,
    /// Requests whose best final mass is within 0.1 kg of the best known.
    pub within_0_1_kg: usize,
    /// Wall time over all requests, s.
    pub wall_s: f64,
    /// `wall_s / solved`, s.
    pub per_solved_s: f64,
}

/// Summarises `outcomes` (one per request) against `best_known` (kg, `None` for a request no
/// method solved: left out).
pub fn summarise(outcomes: &[Outcome], best_known: &[Option<f64>]) -> Summary {
    let mut fractions = Vec::new();
    let mut s = Summary::default();
    for (o, b) in outcomes.iter().zip(best_known) {
        let Some(best) = b else { continue };
        s.requests += 1;
        s.wall_s += o.wall_s;
        if o.converged > 0 {
            s.solved += 1;
        }
        if o.best_kg.is_some_and(|m| m >= best - 0.1) {
            s.within_0_1_kg += 1;
        }
        fractions.push(if o.guesses > 0 {
            f64::from(o.converged) / f64::from(o.guesses)
        } else {
            0.0
        });
    }
    fractions.sort_by(f64::total_cmp);
    s.median_converged_fraction = match fractions.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => fractions[n / 2],
        n => 0.5 * (fractions[n / 2 - 1] + fractions[n / 2]),
    };
    s.per_solved_s = if s.solved > 0 {
        s.wall_s / s.solved as f64
    } else {
        f64::NAN
    };
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> GridSpec {
        GridSpec {
            first_depart_mjd2000: 1827.0,
            last_depart_mjd2000: 2556.0,
            depart_step_days: 1.0,
            tof_min_days: 250.0,
            tof_max_days: 500.0,
            tof_step_days: 2.5,
            m0_kg: 1500.0,
            thrust_n: 0.6,
            isp_s: 3000.0,
            restarts: 8,
            seed: 1,
        }
    }

    #[test]
    fn requests_are_off_the_grid_inside_the_window_and_repeatable() {
        let s = spec();
        let a = draw_requests(&s, 300, 5);
        assert_eq!(a, draw_requests(&s, 300, 5));
        assert_ne!(a, draw_requests(&s, 300, 6));
        for r in &a {
            assert!((1827.0..=2556.0).contains(&r.depart_mjd2000));
            assert!((250.0..=500.0).contains(&r.tof_days));
            assert!((r.depart_mjd2000 - r.depart_mjd2000.round()).abs() >= 0.1 - 1e-12);
            let k = ((r.tof_days - 250.0) / 2.5).round();
            assert!((r.tof_days - 250.0 - 2.5 * k).abs() >= 0.1 - 1e-12);
        }
    }

    #[test]
    fn nearest_neighbours_come_nearest_first() {
        let idx = NeighbourIndex {
            requests: vec![(0.0, 0.0), (10.0, 0.0), (1.0, 1.0), (3.0, 0.0)],
            x: (0..4).map(|i| [i as f64; 8]).collect(),
        };
        let r = Request {
            depart_mjd2000: 0.9,
            tof_days: 0.8,
        };
        let n = idx.nearest(&r, 3);
        assert_eq!(n.iter().map(|x| x[0] as usize).collect::<Vec<_>>(), vec![2, 0, 3]);
        assert_eq!(idx.nearest(&r, 10).len(), 4);
    }

    #[test]
    fn the_summary_counts_only_feasible_requests() {
        let o = |guesses, converged, best_kg, wall_s| Outcome {
            guesses,
            converged,
            best_kg,
            wall_s,
            propagations: 0,
            iterations: 0,
            best: None,
        };
        let outcomes = [
            o(8, 8, Some(1000.0), 1.0),
            o(8, 2, Some(999.0), 3.0),
            o(8, 0, None, 5.0),
            o(8, 0, None, 7.0),
        ];
        let best = [Some(1000.05), Some(1000.0), Some(900.0), None];
        let s = summarise(&outcomes, &best);
        assert_eq!((s.requests, s.solved, s.within_0_1_kg), (3, 2, 1));
        assert_eq!(s.median_converged_fraction, 0.25);
        assert_eq!(s.wall_s, 9.0);
        assert_eq!(s.per_solved_s, 4.5);
    }

    #[test]
    fn warm_guesses_from_a_solution_converge_and_random_ones_mostly_do_not_hurt() {
        // pykep's case A: its own converged costates are a perfect warm guess.
        let p = Problem::PYKEP_CASE_A;
        let best = best_of_random(&p, 4, 1).unwrap();
        let mut g = [0.0; 8];
        g.copy_from_slice(&best.x[..8]);
        let warm = solve_warm(&p, &[g, g]);
        assert_eq!((warm.guesses, warm.converged), (2, 2));
        assert!((warm.best_kg.unwrap() - best.m_final_kg).abs() < 1e-6);
        let random = solve_random(&p, 3, 2);
        assert_eq!(random.guesses, 3);
        assert!(random.propagations > warm.propagations);
    }
}

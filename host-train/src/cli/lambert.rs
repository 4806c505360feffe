//! `traj lambert`: one planar Lambert problem.

use serde_json::json;
use traj_core::constants::{MU_SUN_M3_S2, RAD_PER_DEG};
use traj_core::lambert::{self, Branch, Direction};
use traj_core::state::Vec2;

use super::{CliError, Report};

/// Arguments of `traj lambert`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Departure position X,Y in metres.
    #[arg(long, allow_hyphen_values = true, value_parser = super::parse_pair)]
    pub r1_m: [f64; 2],
    /// Arrival position X,Y in metres.
    #[arg(long, allow_hyphen_values = true, value_parser = super::parse_pair)]
    pub r2_m: [f64; 2],
    /// Time of flight in seconds.
    #[arg(long, allow_negative_numbers = true, value_parser = super::parse_finite)]
    pub tof_s: f64,
    /// Gravitational parameter in m^3/s^2 (default: the Sun, 1.32712440018e20).
    #[arg(long, default_value_t = MU_SUN_M3_S2, value_parser = super::parse_finite)]
    pub mu: f64,
    /// Clockwise motion (orbit normal -z) instead of counter-clockwise.
    #[arg(long)]
    pub retrograde: bool,
    /// Complete revolutions before arrival (0: the direct arc).
    #[arg(long, default_value_t = 0)]
    pub revs: u32,
    /// Which of the two multi-revolution solutions (only with --revs > 0).
    #[arg(long, value_enum, default_value_t = BranchArg::Left)]
    pub branch: BranchArg,
}

/// The two solutions for N > 0 revolutions.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum BranchArg {
    /// Izzo's left branch (x < x_min: the longer-period orbit).
    Left,
    /// Izzo's right branch.
    Right,
}

pub fn run(args: &Args) -> Result<Report, CliError> {
    let r1 = Vec2::new(args.r1_m[0], args.r1_m[1]);
    let r2 = Vec2::new(args.r2_m[0], args.r2_m[1]);
    let direction = if args.retrograde {
        Direction::Retrograde
    } else {
        Direction::Prograde
    };
    let sol = if args.revs == 0 {
        lambert::solve(r1, r2, args.tof_s, args.mu, direction)
    } else {
        let branch = match args.branch {
            BranchArg::Left => Branch::Left,
            BranchArg::Right => Branch::Right,
        };
        lambert::solve_multi_rev(r1, r2, args.tof_s, args.mu, direction, args.revs, branch)
    }
    .map_err(CliError::Lambert)?;
    let angle_deg = lambert::transfer_angle_rad(r1, r2, direction) / RAD_PER_DEG;
    Ok(Report {
        json: json!({
            "v1_m_s": [sol.v1.x, sol.v1.y],
            "v2_m_s": [sol.v2.x, sol.v2.y],
            "iterations": sol.iterations,
            "transfer_angle_deg": angle_deg,
        }),
        text: format!(
            "transfer angle {angle_deg:.6} deg, {} iterations\n  v1 = [{:.6}, {:.6}] m/s\n  v2 = [{:.6}, {:.6}] m/s",
            sol.iterations, sol.v1.x, sol.v1.y, sol.v2.x, sol.v2.y
        ),
    })
}

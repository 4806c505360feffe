//! `traj low-thrust`: low-thrust transfers by the indirect method (traj-core's
//! [`traj_core::lowthrust`]), one module per subcommand, and the problem file they read.

mod benchmark;
mod dataset;
mod generate;
mod problem_file;
mod solve;

use std::path::Path;

use clap::Subcommand;

use super::{CliError, Report};

/// The spacecraft of a low-thrust command (the dataset's default craft: pykep's notebook's).
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct SpacecraftArgs {
    /// Initial mass, kg.
    #[arg(long, default_value_t = 1500.0)]
    pub m0_kg: f64,
    /// Maximum thrust, N.
    #[arg(long, default_value_t = 0.6)]
    pub thrust_n: f64,
    /// Specific impulse, s.
    #[arg(long, default_value_t = 3000.0)]
    pub isp_s: f64,
}

impl SpacecraftArgs {
    /// The solver's spacecraft (checked by the problem it goes into).
    pub fn craft(&self) -> traj_core::lowthrust::Spacecraft {
        traj_core::lowthrust::Spacecraft {
            m0_kg: self.m0_kg,
            thrust_n: self.thrust_n,
            isp_s: self.isp_s,
        }
    }
}

/// Writes `value` as pretty JSON to `path`, atomically.
pub(super) fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(value).map_err(CliError::Json)?;
    crate::atomic::write_atomic(path, text.as_bytes()).map_err(|source| CliError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The subcommands of `traj low-thrust`.
#[derive(Subcommand, Debug)]
pub enum LowThrustCommand {
    /// Solve one rendezvous from a problem file (PROBLEM.json): random starts of the
    /// costates, the best converged transfer, its trajectory (CSV) and a figure.
    Solve(solve::Args),
    /// Build the minimum-fuel Earth->Mars dataset over a grid of departures and times of
    /// flight (continuation along the grid, checkpointed, resumable).
    Dataset(dataset::Args),
    /// Measure guesses on held-out requests (off the dataset's grid): random restarts against
    /// the nearest training transfers' costates, same solver and checks.
    Benchmark(benchmark::Args),
    /// Costate guesses for one Earth->Mars rendezvous from a low-thrust model, each solved
    /// by the indirect method.
    Generate(generate::Args),
}

/// Runs a `traj low-thrust` subcommand.
pub fn run(command: &LowThrustCommand) -> Result<Report, CliError> {
    match command {
        LowThrustCommand::Solve(a) => solve::run(a),
        LowThrustCommand::Dataset(a) => dataset::run(a),
        LowThrustCommand::Benchmark(a) => benchmark::run(a),
        LowThrustCommand::Generate(a) => generate::run(a),
    }
}

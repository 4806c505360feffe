//! `traj low-thrust`: low-thrust transfers by the indirect method (traj-core's
//! [`traj_core::lowthrust`]), one module per subcommand, and the problem file they read.

mod benchmark;
mod dataset;
mod generate;
mod problem_file;
mod solve;

use clap::Subcommand;

use super::{CliError, Report};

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

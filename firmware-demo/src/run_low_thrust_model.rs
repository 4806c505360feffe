//! The low-thrust model mode (the `low-thrust-model` feature): one guess for a held-out
//! minimum-fuel Earth->Mars request sampled onboard from the embedded low-thrust model
//! ([`low_thrust_model`](crate::low_thrust_model)), then solved by the indirect method from it,
//! logged over defmt.
//!
//! Log records (defmt, INFO), the solution line as the `low-thrust` mode's
//! ([`run_low_thrust::log_solution`](crate::run_low_thrust::log_solution)):
//!
//! ```text
//! low-thrust model: ngf <n>, <n> nodes, request MJD2000 <f64> + <f64> d, seed <u64> index <u64>
//! low-thrust model guess: <hex> x 8 evaluations <u64>
//! stack: phase low-thrust model guess: high-water <bytes> bytes
//! stack: phase low-thrust solve (model guess): high-water <bytes> bytes
//! low-thrust: converged <bool> ... (as the low-thrust mode)
//! low-thrust x: <hex> x 8
//! done: low-thrust model, <m> marks
//! ```
//!
//! Marks for the instruction-counting plugin: 0 before the guess, 1 after it (before the
//! solve), 2 after the solve.

use traj_core::lowthrust::{self, Shooting};
use traj_core::nn::Ncsnv2;
use traj_core::weights::WeightsView;

use crate::exit::ExitCode;
use crate::low_thrust_model::{self, DrawError};
use crate::marks::traj_fw_mark;
use crate::{run_low_thrust, stack};

/// The caller's statics of this mode.
pub struct Buffers {
    /// The sampler's scratch, `low_thrust_model::SCRATCH_LEN` f32.
    pub scratch: &'static mut [f32],
    /// The guess image, `IMAGE_LEN` f32.
    pub image: &'static mut [f32],
    /// The request's known values and where they are known, `IMAGE_LEN` each.
    pub values: &'static mut [f32],
    /// See `values`.
    pub known: &'static mut [bool],
}

/// Draws the guess, solves from it and logs both; the error is the exit code to end with.
pub fn run(weights: &'static [u8], b: Buffers) -> Result<(), ExitCode> {
    let view = WeightsView::from_bytes(weights).map_err(|e| {
        defmt::error!("weights: {}", e);
        ExitCode::BadWeights
    })?;
    let net = Ncsnv2::new(&view).map_err(|e| {
        defmt::error!("network: {}", e);
        ExitCode::Other
    })?;
    let h = view.header();
    let problem = low_thrust_model::problem().map_err(|e| {
        defmt::error!("request: {}", e);
        ExitCode::Other
    })?;
    let options = low_thrust_model::options();
    let shooting = Shooting::new(&problem, options.tol).map_err(|e| {
        defmt::error!("request: {}", e);
        ExitCode::Other
    })?;
    defmt::info!(
        "low-thrust model: ngf {=u32}, {=u32} nodes, request MJD2000 {=f64} + {=f64} d, seed {=u64} index {=u64}",
        h.ngf,
        h.nodes,
        low_thrust_model::DEPART_MJD2000,
        low_thrust_model::TOF_DAYS,
        low_thrust_model::SEED,
        low_thrust_model::INDEX
    );
    traj_fw_mark(0);
    let drawn = low_thrust_model::draw(&net, &h.scaling, &shooting, b.values, b.known, b.scratch, b.image);
    traj_fw_mark(1);
    stack::end_phase("low-thrust model guess");
    let start = drawn.map_err(|e| {
        match e {
            DrawError::Guess(g) => defmt::error!("guess: {}", g),
            DrawError::Sample(s) => defmt::error!("sampling: {}", s),
        }
        ExitCode::Other
    })?;
    let g = start.map(f64::to_bits);
    defmt::info!(
        "low-thrust model guess: {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} evaluations {=u64}",
        g[0],
        g[1],
        g[2],
        g[3],
        g[4],
        g[5],
        g[6],
        g[7],
        traj_core::lowthrust::guess::FEW_STEP.inpainted_evaluations(traj_core::lowthrust::guess::FEW_STEP_GUIDANCE)
    );
    let solution = lowthrust::solve_from(&problem, &start, &options);
    traj_fw_mark(2);
    stack::end_phase("low-thrust solve (model guess)");
    let s = solution.map_err(|e| {
        defmt::error!("request: {}", e);
        ExitCode::Other
    })?;
    run_low_thrust::log_solution(&s);
    defmt::info!("done: low-thrust model, {=u32} marks", crate::marks::passed());
    Ok(())
}

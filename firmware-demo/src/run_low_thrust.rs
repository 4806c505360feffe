//! The low-thrust mode (the `low-thrust` feature): one minimum-fuel solve of pykep's case A by
//! the indirect method (`traj_core::lowthrust::solve_from`) from the stored costate guess of
//! [`low_thrust`](crate::low_thrust), logged over defmt. No weights, no sampling: this build
//! measures the solver alone.
//!
//! Log records (defmt, INFO); floats as numbers and as IEEE 754 bit patterns (hex), which the
//! host test compares:
//!
//! ```text
//! low-thrust: case A, m0 <kg> kg, thrust <N> N, isp <s> s, tof <s> s, eps_start <f64> eps_final <f64>
//! low-thrust guess: <hex> x 8
//! stack: phase low-thrust solve (case A): high-water <bytes> bytes
//! low-thrust: converged <bool> failure <Option<Failure>> m_final_kg <f64> bits <hex> residual <f64> bits <hex> thrust_arcs <u32> iterations <u32> levels <u32> propagations <u32> steps <u32> rejected <u32> evaluations <u32> eps <f64> bits <hex> hamiltonian_drift <f64> bits <hex> tof_s <f64> bits <hex>
//! low-thrust x: <hex> x 8
//! done: low-thrust solve, <m> marks
//! ```
//!
//! Marks for the instruction-counting plugin: 0 before the solve, 1 after it.

use traj_core::lowthrust::{self, ProblemError};

use crate::low_thrust;
use crate::marks::traj_fw_mark;
use crate::stack;

/// Solves case A from the stored guess and logs the solution. A start that does not converge
/// is a result (logged with its reason, exit 0); only a request the solver refuses is an error.
pub fn run() -> Result<(), ProblemError> {
    let problem = low_thrust::case_a();
    let options = low_thrust::options();
    let start = low_thrust::guess();
    defmt::info!(
        "low-thrust: case A, m0 {=f64} kg, thrust {=f64} N, isp {=f64} s, tof {=f64} s, eps_start {=f64} eps_final {=f64}",
        problem.craft.m0_kg,
        problem.craft.thrust_n,
        problem.craft.isp_s,
        problem.tof_s,
        options.eps_start,
        options.eps_final
    );
    let g = &low_thrust::GUESS_BITS;
    defmt::info!(
        "low-thrust guess: {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x}",
        g[0],
        g[1],
        g[2],
        g[3],
        g[4],
        g[5],
        g[6],
        g[7]
    );
    traj_fw_mark(0);
    let solution = lowthrust::solve_from(&problem, &start, &options);
    traj_fw_mark(1);
    stack::end_phase("low-thrust solve (case A)");
    let s = solution?;
    log_solution(&s);
    defmt::info!("done: low-thrust solve, {=u32} marks", crate::marks::passed());
    Ok(())
}

/// Logs a low-thrust solution: the solution line and the decision vector's bits (module docs).
pub fn log_solution(s: &lowthrust::Solution) {
    defmt::info!(
        "low-thrust: converged {=bool} failure {} m_final_kg {=f64} bits {=u64:#018x} residual {=f64} bits {=u64:#018x} thrust_arcs {=u32} iterations {=u32} levels {=u32} propagations {=u32} steps {=u32} rejected {=u32} evaluations {=u32} eps {=f64} bits {=u64:#018x} hamiltonian_drift {=f64} bits {=u64:#018x} tof_s {=f64} bits {=u64:#018x}",
        s.converged,
        s.failure,
        s.m_final_kg,
        s.m_final_kg.to_bits(),
        s.residual,
        s.residual.to_bits(),
        s.thrust_arcs,
        s.iterations,
        s.levels,
        s.propagations,
        s.integrator.steps,
        s.integrator.rejected,
        s.integrator.evaluations,
        s.eps,
        s.eps.to_bits(),
        s.hamiltonian_drift,
        s.hamiltonian_drift.to_bits(),
        s.tof_s,
        s.tof_s.to_bits()
    );
    let x = s.x.map(f64::to_bits);
    defmt::info!(
        "low-thrust x: {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x} {=u64:#018x}",
        x[0],
        x[1],
        x[2],
        x[3],
        x[4],
        x[5],
        x[6],
        x[7]
    );
}

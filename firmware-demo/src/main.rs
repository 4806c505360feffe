//! traj-core on a Cortex-M4F (run under QEMU `mps2-an386`): the shipped ngf 8 fp16 weights in
//! flash, onboard annealed Langevin sampling, the fixed-step RK8 DRN and the multiple-shooting
//! corrector, logged over defmt
//! (semihosting). See `README.md` beside `Cargo.toml` for what it logs, the exit codes, the
//! footprint and the instruction counts.
//!
//! - [`config`]: seed, trajectory count, the reduced CI schedule, the build-time condition
//!   (`TRAJ_DEPART`, `TRAJ_TOF_DAYS`: the conditioned mode) (shared with the host test).
//! - [`run`]: the run itself. [`exit`](mod@exit): exit codes. [`stack`]: the stack high-water mark.
//! - [`marks`]: phase marks for the instruction-counting QEMU plugin.
//! - `low_thrust`, `run_low_thrust` (the `low-thrust` feature only): pykep's case A solved
//!   onboard by `traj_core::lowthrust` from a stored costate guess, instead of the demo above.
//! - `low_thrust_model`, `run_low_thrust_model` (the `low-thrust-model` feature only): a
//!   held-out low-thrust request solved from a guess sampled onboard from the embedded
//!   low-thrust model.
#![no_std]
#![no_main]
// The low-thrust build runs only the solver: the demo's modules stay compiled but unused.
#![cfg_attr(
    any(feature = "low-thrust", feature = "low-thrust-model"),
    allow(dead_code, unused_imports)
)]

mod config;
mod exit;
#[cfg(any(feature = "low-thrust", feature = "low-thrust-model"))]
mod low_thrust;
#[cfg(feature = "low-thrust-model")]
mod low_thrust_model;
mod marks;
mod run;
#[cfg(any(feature = "low-thrust", feature = "low-thrust-model"))]
mod run_low_thrust;
#[cfg(feature = "low-thrust-model")]
mod run_low_thrust_model;
mod stack;

use core::panic::PanicInfo;

use cortex_m_rt::entry;
use defmt_semihosting as _;

use exit::{ExitCode, exit};
use run::{Buffers, IMAGE_LEN, KNOWN_LEN, SCRATCH_LEN, TRAJ_LEN, WORK_LEN};

/// The embedded weight file, 16-byte aligned in flash. `build.rs` copies the shipped model's
/// f16 weights (`traj_models::F16_TRAJW`), or the file `TRAJ_WEIGHTS` names, to OUT_DIR
/// (with one byte flipped under the `corrupt-weights` feature, so that build must exit with
/// [`ExitCode::BadWeights`]).
static WEIGHTS: &[u8] = traj_core::include_weights!(concat!(env!("OUT_DIR"), "/weights.trajw"));

/// f32 values the scratch is short by: 1 under the `test-small-scratch` feature (the run must
/// exit with [`ExitCode::BufferTooSmall`]), else 0.
const SCRATCH_SHORT: usize = cfg!(feature = "test-small-scratch") as usize;

#[cfg(not(any(feature = "low-thrust", feature = "low-thrust-model")))]
#[entry]
fn main() -> ! {
    // cortex-m-rt turns these `static mut`s into `&'static mut` references that only this
    // call holds (safe code): the buffers live in .bss, not on the stack, so the stack
    // high-water mark measures call depth only.
    static mut SCRATCH: [f32; SCRATCH_LEN - SCRATCH_SHORT] = [0.0; SCRATCH_LEN - SCRATCH_SHORT];
    static mut IMAGE: [f32; IMAGE_LEN] = [0.0; IMAGE_LEN];
    static mut TRAJ: [f64; TRAJ_LEN] = [0.0; TRAJ_LEN];
    static mut WORK: [f64; WORK_LEN] = [0.0; WORK_LEN];
    // Conditioned mode only (TRAJ_DEPART / TRAJ_TOF_DAYS at build time); 0 bytes otherwise.
    static mut KNOWN_VALUES: [f32; KNOWN_LEN] = [0.0; KNOWN_LEN];
    static mut KNOWN: [bool; KNOWN_LEN] = [false; KNOWN_LEN];
    static mut START: [f32; KNOWN_LEN] = [0.0; KNOWN_LEN];

    stack::paint();
    let result = run::run(
        WEIGHTS,
        Buffers {
            scratch: SCRATCH,
            image: IMAGE,
            traj: TRAJ,
            work: WORK,
            known_values: KNOWN_VALUES,
            known: KNOWN,
            start: START,
        },
    );
    log_stack_high_water();
    let code = match result {
        Ok(()) => ExitCode::Success,
        Err(failure) => {
            let code = failure.exit_code();
            defmt::error!("failed: {}; exit code {} ({=u8})", failure, code, code as u8);
            code
        }
    };
    exit(code)
}

/// The low-thrust mode (`low-thrust` feature): pykep's case A solved from the stored guess
/// (`src/run_low_thrust.rs`); no weights, no buffers of the demo. Its only failure is a request
/// the solver refuses (exit code 5, `Other`).
#[cfg(all(feature = "low-thrust", not(feature = "low-thrust-model")))]
#[entry]
fn main() -> ! {
    stack::paint();
    let result = run_low_thrust::run();
    log_stack_high_water();
    let code = match result {
        Ok(()) => ExitCode::Success,
        Err(e) => {
            let code = ExitCode::Other;
            defmt::error!("failed: LowThrust({}); exit code {} ({=u8})", e, code, code as u8);
            code
        }
    };
    exit(code)
}

/// The low-thrust model mode (`low-thrust-model` feature): a guess sampled onboard from the
/// embedded low-thrust model (`build.rs` embeds `traj_models::low_thrust`'s f16 file in this
/// build), then solved (`src/run_low_thrust_model.rs`).
#[cfg(feature = "low-thrust-model")]
#[entry]
fn main() -> ! {
    static mut SCRATCH: [f32; low_thrust_model::SCRATCH_LEN] = [0.0; low_thrust_model::SCRATCH_LEN];
    static mut IMAGE: [f32; low_thrust_model::IMAGE_LEN] = [0.0; low_thrust_model::IMAGE_LEN];
    static mut VALUES: [f32; low_thrust_model::IMAGE_LEN] = [0.0; low_thrust_model::IMAGE_LEN];
    static mut KNOWN: [bool; low_thrust_model::IMAGE_LEN] = [false; low_thrust_model::IMAGE_LEN];
    stack::paint();
    let result = run_low_thrust_model::run(
        WEIGHTS,
        run_low_thrust_model::Buffers {
            scratch: SCRATCH,
            image: IMAGE,
            values: VALUES,
            known: KNOWN,
        },
    );
    log_stack_high_water();
    let code = match result {
        Ok(()) => ExitCode::Success,
        Err(code) => {
            defmt::error!("failed: exit code {} ({=u8})", code, code as u8);
            code
        }
    };
    exit(code)
}

/// Logs the run's stack high-water mark against the RAM left after the statics (every mode's
/// last line before its exit).
fn log_stack_high_water() {
    defmt::info!(
        "stack: high-water {=usize} bytes of {=usize} (the RAM left after the statics)",
        stack::run_high_water_bytes(),
        stack::region_bytes()
    );
}

/// A panic is a bug (every bad input has a typed error): log it and exit with its own code.
#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    defmt::error!("panic: {}", defmt::Display2Format(info));
    exit(ExitCode::Panic)
}

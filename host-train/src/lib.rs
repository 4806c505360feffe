//! # traj-host
//!
//! The library behind the `traj` command-line tool: dataset generation, file formats,
//! figures and (with the training issue) NCSNv2 training with tch.
#![deny(unsafe_code)]

pub mod atomic;
pub mod cli;
pub mod dataset;
pub mod evaluate;
#[cfg(feature = "torch")]
pub mod export;
pub mod figures;
pub mod generate;
pub mod interrupt;
pub mod low_thrust;
#[cfg(feature = "torch")]
pub mod model;
pub mod npy;
pub mod plot;
pub mod refine;
pub mod sample;
pub mod schedule;
pub mod stats;
#[cfg(feature = "torch")]
pub mod torch_info;
#[cfg(feature = "torch")]
pub mod train;

/// Serialises the unit tests that draw from libtorch's process-wide generator (model
/// initialisation, `Tensor::rand`): `cargo test` runs tests on parallel threads, and a test
/// that seeds the generator and compares two draws must see no other test's draws between.
#[cfg(all(test, feature = "torch"))]
pub(crate) fn torch_rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A test that panicked while holding the lock leaves nothing to repair.
    LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

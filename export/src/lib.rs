//! # traj-export
//!
//! Writers for the two formats a trained NCSNv2 leaves the host in:
//!
//! - [`flat`]: the versioned, checksummed flat weight format (fp16 or fp32) that `traj-core`
//!   reads in place from flash (`traj_core::weights`); the byte layout is specified in
//!   `core/src/weights/FORMAT.md`.
//! - [`onnx`]: the NCSNv2 graph as an ONNX model (opset 17, f32 initializers) for onnxruntime,
//!   tract and Netron, written with `tract_onnx::pb` and prost because libtorch has no ONNX
//!   exporter.
//!
//! Both take the network's variables as [`NamedTensor`]s (PyTorch `state_dict` names, f32),
//! so this crate does not depend on libtorch; `traj export` in `traj-host` hands them over
//! from a training run and checks what was written against the tch forward pass.
#![deny(unsafe_code)]
#![warn(missing_docs)]
// A library reports through its return values: it never prints or ends the process (its unit
// tests may print).
#![cfg_attr(not(test), deny(clippy::print_stdout, clippy::print_stderr, clippy::exit))]

pub mod flat;
pub mod onnx;
mod tensor;

pub use tensor::NamedTensor;

//! # traj-host
//!
//! The library behind the `traj` command-line tool: dataset generation, file formats,
//! figures and (with the training issue) NCSNv2 training with tch.
#![deny(unsafe_code)]

pub mod atomic;
pub mod npy;
pub mod plot;
pub mod torch_info;

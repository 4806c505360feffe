//! # traj-host
//!
//! The library behind the `traj` command-line tool: dataset generation, file formats,
//! figures and (with the training issue) NCSNv2 training with tch.
#![deny(unsafe_code)]

pub mod atomic;
pub mod cli;
pub mod dataset;
pub mod evaluate;
pub mod export;
pub mod figures;
pub mod generate;
pub mod model;
pub mod npy;
pub mod plot;
pub mod refine;
pub mod sample;
pub mod schedule;
pub mod stats;
pub mod torch_info;
pub mod train;

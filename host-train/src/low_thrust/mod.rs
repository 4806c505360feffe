//! Low-thrust transfers on the host: the dataset of optimal Earth->Mars rendezvous built by
//! continuation along a departure / time-of-flight grid ([`dataset`]), and its training images
//! for the low-thrust family ([`images`]).
//!
//! The solver itself is `traj_core::lowthrust`; this module adds what needs files, threads and
//! a progress report.

pub mod benchmark;
pub mod dataset;
pub mod images;
pub mod model;

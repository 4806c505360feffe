//! # traj-export
//!
//! Writers for the flat weight format that `traj-core` reads and for ONNX. The writers
//! arrive with the export issue; this crate holds the place in the workspace so the
//! layout the user asked for is stable.
#![deny(unsafe_code)]

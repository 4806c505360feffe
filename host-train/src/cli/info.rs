//! `traj info`: versions and the libtorch runtime.

use serde_json::json;

use super::{CliError, Report};

/// Arguments of `traj info` (none).
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: &Args) -> Result<Report, CliError> {
    #[cfg(feature = "torch")]
    let torch = crate::torch_info::libtorch_summary();
    // An inference-only build (`--no-default-features`) links no libtorch.
    #[cfg(not(feature = "torch"))]
    let torch = serde_json::Value::Null;
    let json = json!({ "traj_version": env!("CARGO_PKG_VERSION"), "libtorch": torch });
    let text = serde_json::to_string_pretty(&json).unwrap_or_default();
    Ok(Report { json, text })
}

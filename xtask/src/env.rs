//! The environment every child cargo command and every `traj` run gets.
//!
//! tch 0.26 (torch-sys) is built against the venv's PyTorch: `LIBTORCH_USE_PYTORCH=1` makes
//! its build script ask Python for libtorch, and it runs `python` from `PATH` when
//! `VIRTUAL_ENV` is set, so the venv's `bin/` goes first on `PATH`. Keeping these the same on
//! every call also keeps torch-sys from rebuilding (it reruns when `LIBTORCH_USE_PYTORCH`
//! changes).
//!
//! At run time `traj` finds libtorch through the rpath that `host-train/build.rs` adds, but
//! that link argument applies to traj-host's own targets only: other crates' test binaries
//! that link traj-host (e.g. traj-tests) need `torch/lib` on `LD_LIBRARY_PATH`, so it is
//! prepended here as well.

use std::ffi::OsString;
use std::process::Command;

use crate::paths;

/// The variables to set, as `(name, value)` pairs.
pub fn vars() -> Vec<(&'static str, OsString)> {
    let venv = paths::venv();
    let mut path = vec![venv.join("bin")];
    if let Some(old) = std::env::var_os("PATH") {
        path.extend(std::env::split_paths(&old));
    }
    let path = std::env::join_paths(path).unwrap_or_else(|_| OsString::from("/usr/bin:/bin"));
    let mut vars = vec![
        ("VIRTUAL_ENV", venv.into_os_string()),
        ("PATH", path),
        ("LIBTORCH_USE_PYTORCH", OsString::from("1")),
    ];
    if let Some(torch_lib) = paths::venv_site_packages().map(|s| s.join("torch").join("lib")) {
        let mut dirs = vec![torch_lib];
        if let Some(old) = std::env::var_os("LD_LIBRARY_PATH") {
            dirs.extend(std::env::split_paths(&old));
        }
        if let Ok(joined) = std::env::join_paths(dirs) {
            vars.push(("LD_LIBRARY_PATH", joined));
        }
    }
    vars
}

/// Applies [`vars`] to `cmd` and drops variables that would confuse a nested build
/// (`PYTHONHOME`, and the ones `cargo run` set for xtask itself).
pub fn apply(cmd: &mut Command) -> &mut Command {
    for name in [
        "PYTHONHOME",
        "CARGO_MANIFEST_DIR",
        "CARGO_PKG_NAME",
        "CARGO_PRIMARY_PACKAGE",
    ] {
        cmd.env_remove(name);
    }
    cmd.envs(vars())
}

//! Rust pieces installed through rustup: the Cortex-M4F target and llvm-tools.
//!
//! The check looks into the active toolchain's sysroot (`rustc --print sysroot`), which is
//! cheaper than `rustup ... list` and answers for the toolchain cargo actually uses.

use std::path::PathBuf;
use std::process::Command;

use crate::{paths, proc};

/// The firmware target (Cortex-M4F, hard float).
pub const THUMB: &str = "thumbv7em-none-eabihf";

/// Makes sure `rustup target add thumbv7em-none-eabihf` has been done.
pub fn ensure_thumb_target() -> Result<String, String> {
    let sysroot = sysroot()?;
    if sysroot.join("lib/rustlib").join(THUMB).join("lib").is_dir() {
        return Ok("present".to_owned());
    }
    rustup(&["target", "add", THUMB])?;
    Ok(format!("installed (rustup target add {THUMB})"))
}

/// Makes sure `rustup component add llvm-tools` has been done (for `llvm-size` etc.).
pub fn ensure_llvm_tools() -> Result<String, String> {
    let sysroot = sysroot()?;
    let present = std::fs::read_dir(sysroot.join("lib/rustlib"))
        .map_err(|e| format!("cannot read the sysroot: {e}"))?
        .filter_map(Result::ok)
        .any(|host| host.path().join("bin").join("llvm-size").exists());
    if present {
        return Ok("present".to_owned());
    }
    rustup(&["component", "add", "llvm-tools"])?;
    Ok("installed (rustup component add llvm-tools)".to_owned())
}

fn sysroot() -> Result<PathBuf, String> {
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let out = proc::output(Command::new(rustc).args(["--print", "sysroot"])).ok_or("`rustc --print sysroot` failed")?;
    Ok(PathBuf::from(out.trim()))
}

fn rustup(args: &[&str]) -> Result<(), String> {
    if !paths::on_path("rustup") {
        return Err(format!(
            "rustup is not on PATH; install the equivalent of `rustup {}` by hand",
            args.join(" ")
        ));
    }
    proc::run(Command::new("rustup").args(args))
}

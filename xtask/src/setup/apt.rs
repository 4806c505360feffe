//! Debian packages: `qemu-system-arm`, to run the firmware under emulation.
//!
//! Installed with apt-get when running as root (`apt-get update` only if the first try
//! fails, since the package lists may be stale or absent); otherwise the exact command is
//! printed for the user. Skipped when the program is already on `PATH`.

use std::process::Command;

use crate::{paths, proc};

/// The QEMU program the firmware runner uses.
pub const QEMU: &str = "qemu-system-arm";

/// The apt packages to install, with no recommends.
const PACKAGES: &[&str] = &["qemu-system-arm"];

/// Makes sure `qemu-system-arm` is on `PATH`, installing it when root.
pub fn ensure_qemu() -> Result<String, String> {
    if paths::on_path(QEMU) {
        return Ok("present".to_owned());
    }
    let command = format!(
        "apt-get install -y --no-install-recommends {}",
        PACKAGES.join(" ")
    );
    if !is_root() {
        return Err(format!(
            "{QEMU} is missing and this is not root; run: sudo apt-get update && sudo {command}"
        ));
    }
    if !paths::on_path("apt-get") {
        return Err(format!(
            "{QEMU} is missing and there is no apt-get; install QEMU by hand"
        ));
    }
    if install().is_err() {
        eprintln!("xtask:   apt-get install failed; running apt-get update and trying again");
        proc::run(apt_get().arg("update"))?;
        install()?;
    }
    if paths::on_path(QEMU) {
        Ok(format!("installed ({command})"))
    } else {
        Err(format!(
            "`{command}` succeeded but {QEMU} is still not on PATH"
        ))
    }
}

fn install() -> Result<(), String> {
    proc::run(
        apt_get()
            .args(["install", "-y", "--no-install-recommends"])
            .args(PACKAGES),
    )
}

fn apt_get() -> Command {
    let mut cmd = Command::new("apt-get");
    cmd.env("DEBIAN_FRONTEND", "noninteractive");
    cmd
}

/// Whether the effective user is root (from `/proc/self/status`, else `id -u`).
fn is_root() -> bool {
    if let Ok(status) = std::fs::read_to_string("/proc/self/status")
        && let Some(line) = status.lines().find(|l| l.starts_with("Uid:"))
    {
        // Uid: real effective saved fs
        return line.split_whitespace().nth(2) == Some("0");
    }
    proc::output(Command::new("id").arg("-u")).is_some_and(|out| out.trim() == "0")
}

//! Debian packages: `qemu-system-arm`, to run the firmware and the C example under
//! emulation, and `gcc-arm-none-eabi` with `libnewlib-arm-none-eabi` (newlib and its
//! semihosting `librdimon`), to build the C example for the Cortex-M4F.
//!
//! Installed with apt-get when running as root (`apt-get update` only if the first try
//! fails, since the package lists may be stale or absent); otherwise the exact command is
//! printed for the user. Skipped when the program is already on `PATH`.

use std::process::Command;

use crate::{paths, proc};

/// The QEMU program the firmware runner uses.
pub const QEMU: &str = "qemu-system-arm";

/// The cross compiler of the C example.
pub const ARM_GCC: &str = "arm-none-eabi-gcc";

/// Makes sure `qemu-system-arm` is on `PATH`, installing it when root.
pub fn ensure_qemu() -> Result<String, String> {
    ensure(QEMU, &["qemu-system-arm"], || paths::on_path(QEMU))
}

/// Makes sure `arm-none-eabi-gcc` and newlib's `librdimon.a` are there, installing them when
/// root.
pub fn ensure_arm_gcc() -> Result<String, String> {
    ensure(ARM_GCC, &["gcc-arm-none-eabi", "libnewlib-arm-none-eabi"], have_arm_gcc)
}

/// Whether the cross compiler runs and finds newlib's semihosting library.
pub fn have_arm_gcc() -> bool {
    proc::output(Command::new(ARM_GCC).arg("-print-file-name=librdimon.a"))
        .is_some_and(|path| std::path::Path::new(path.trim()).is_absolute())
}

/// Installs `packages` (no recommends) unless `present()`, for `program`.
fn ensure(program: &str, packages: &[&str], present: impl Fn() -> bool) -> Result<String, String> {
    if present() {
        return Ok("present".to_owned());
    }
    let command = format!("apt-get install -y --no-install-recommends {}", packages.join(" "));
    if !is_root() {
        return Err(format!(
            "{program} is missing and this is not root; run: sudo apt-get update && sudo {command}"
        ));
    }
    if !paths::on_path("apt-get") {
        return Err(format!(
            "{program} is missing and there is no apt-get; install it by hand ({command})"
        ));
    }
    let install = || {
        proc::run(
            apt_get()
                .args(["install", "-y", "--no-install-recommends"])
                .args(packages),
        )
    };
    if install().is_err() {
        eprintln!("xtask:   apt-get install failed; running apt-get update and trying again");
        proc::run(apt_get().arg("update"))?;
        install()?;
    }
    if present() {
        Ok(format!("installed ({command})"))
    } else {
        Err(format!("`{command}` succeeded but {program} is still not usable"))
    }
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

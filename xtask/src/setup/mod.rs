//! The idempotent set-up that every command runs first.
//!
//! Each piece checks cheaply whether it is already done (a file, a folder, a program on
//! `PATH`) and only then installs; with everything present the whole set-up takes a few
//! tens of milliseconds. The time it took is printed at the end.

mod apt;
mod rustup;
mod venv;

use std::time::Instant;

/// One set-up piece: its name, the check-and-install function, and whether it is required.
type Piece = (&'static str, fn() -> Result<String, String>, bool);

/// Runs every set-up piece, prints what each did and the total set-up time.
///
/// Required pieces (the venv with PyTorch, the thumb target) fail the set-up; optional ones
/// (llvm-tools, qemu-system-arm, the arm cross compiler) only warn, and the steps that need
/// them fail with the reason.
pub fn run() -> Result<(), String> {
    let start = Instant::now();
    eprintln!("xtask: set-up (checks first; installs only what is missing)");
    let pieces: [Piece; 5] = [
        ("python venv + torch", venv::ensure, true),
        ("rust target thumbv7em-none-eabihf", rustup::ensure_thumb_target, true),
        ("rust component llvm-tools", rustup::ensure_llvm_tools, false),
        ("debian package qemu-system-arm", apt::ensure_qemu, false),
        (
            "debian packages gcc-arm-none-eabi, libnewlib-arm-none-eabi",
            apt::ensure_arm_gcc,
            false,
        ),
    ];
    let mut errors = Vec::new();
    for (name, ensure, required) in pieces {
        let piece_start = Instant::now();
        let result = ensure();
        let took = piece_start.elapsed().as_secs_f64();
        match result {
            Ok(what) => eprintln!("xtask:   {name}: {what} ({took:.2} s)"),
            Err(why) if required => {
                eprintln!("xtask:   {name}: ERROR: {why} ({took:.2} s)");
                errors.push(format!("{name}: {why}"));
            }
            Err(why) => eprintln!("xtask:   {name}: warning: {why} ({took:.2} s)"),
        }
    }
    eprintln!("xtask: set-up took {:.2} s", start.elapsed().as_secs_f64());
    if errors.is_empty() {
        Ok(())
    } else {
        Err(format!("set-up failed: {}", errors.join("; ")))
    }
}

/// Whether `qemu-system-arm` can be run (for the firmware steps).
pub fn have_qemu() -> bool {
    crate::paths::on_path(apt::QEMU)
}

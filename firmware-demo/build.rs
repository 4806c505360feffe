//! Puts `memory.x` where the linker finds it, links with cortex-m-rt's `link.x` (which
//! includes `memory.x`) and defmt's `defmt.x`, and copies the weights to embed to
//! `OUT_DIR/weights.trajw` for `include_weights!` (with one payload byte flipped under the
//! `corrupt-weights` feature).
//!
//! `link/memory.x` gives the part's budget, FLASH 1 MiB and RAM 256 KiB. The build-time variables
//! `TRAJ_FLASH_KIB` and `TRAJ_RAM_KIB` (decimal KiB) give another part's instead, e.g. 2048
//! and 256 for a 2 MiB part; the linker then checks the build against those. QEMU's
//! mps2-an386 holds 4 MiB at each of the two origins, so any budget up to that runs. The file
//! sits in `link/`, not beside `Cargo.toml`: the linker looks for an `INCLUDE`d file in its
//! working directory (this folder) before the search paths, so a `memory.x` here would win over
//! the one this script writes.
//!
//! The weights are the shipped model's f16 file, or the `.trajw` file (f16 or f32) that the
//! build-time variable `TRAJ_WEIGHTS` names. The file is validated here
//! (`WeightsView::from_bytes`: header, table, CRC), and its filter count and node count go
//! to the compiler as `TRAJ_FW_NGF` and `TRAJ_FW_NODES`, which size the static buffers
//! (`src/config.rs`): a build fits the network it embeds.

use std::path::{Path, PathBuf};

use traj_core::weights::WeightsView;

/// The shipped model's f16 weights (`traj_models`, the one definition of the shipped model).
const SHIPPED_WEIGHTS: &str = traj_models::F16_TRAJW;

/// The build-time variable that names other weights to embed.
const WEIGHTS_VAR: &str = "TRAJ_WEIGHTS";

/// The build-time variables that give another part's flash and RAM, in KiB.
const FLASH_VAR: &str = "TRAJ_FLASH_KIB";
const RAM_VAR: &str = "TRAJ_RAM_KIB";

/// The largest budget QEMU's mps2-an386 holds at each origin (its 4 MiB SSRAMs), KiB.
const QEMU_MAX_KIB: u32 = 4096;

/// The linker's memory regions: `link/memory.x`, or its origins with the lengths of
/// `TRAJ_FLASH_KIB` / `TRAJ_RAM_KIB` where either is set (the other keeps memory.x's).
fn memory_x() -> String {
    let default = include_str!("link/memory.x");
    let kib = |var: &str| -> Option<u32> {
        let text = std::env::var(var).ok()?;
        match text.trim().parse::<u32>() {
            Ok(v) if (1..=QEMU_MAX_KIB).contains(&v) => Some(v),
            _ => fail_var(var, &text),
        }
    };
    let (flash, ram) = (kib(FLASH_VAR), kib(RAM_VAR));
    if flash.is_none() && ram.is_none() {
        return default.to_owned();
    }
    default
        .lines()
        .map(|line| {
            let t = line.trim_start();
            let len = if t.starts_with("FLASH ") {
                flash
            } else if t.starts_with("RAM ") {
                ram
            } else {
                None
            };
            match (len, line.find("LENGTH")) {
                (Some(k), Some(at)) => format!("{}LENGTH = {k}K", &line[..at]),
                _ => line.to_owned(),
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

/// Ends the build on a memory variable that is not a size this build can use.
fn fail_var(var: &str, text: &str) -> ! {
    eprintln!("firmware-demo: {var}={text:?} is not a size in KiB from 1 to {QEMU_MAX_KIB}");
    std::process::exit(1)
}

/// The reader's alignment (`traj_core::weights::format::ALIGN`).
const ALIGN: usize = traj_core::weights::format::ALIGN;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("memory.x"), memory_x()).expect("write memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=link/memory.x");
    println!("cargo:rerun-if-env-changed={FLASH_VAR}");
    println!("cargo:rerun-if-env-changed={RAM_VAR}");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    println!("cargo:rustc-link-arg-bins=-Tdefmt.x");

    println!("cargo:rerun-if-env-changed={WEIGHTS_VAR}");
    // The low-thrust model mode embeds the low-thrust model; every other build the shipped one.
    let default = if std::env::var_os("CARGO_FEATURE_LOW_THRUST_MODEL").is_some() {
        traj_models::low_thrust::F16_TRAJW
    } else {
        SHIPPED_WEIGHTS
    };
    let src = std::env::var_os(WEIGHTS_VAR).map_or_else(|| PathBuf::from(default), PathBuf::from);
    println!("cargo:rerun-if-changed={}", src.display());
    let mut bytes = std::fs::read(&src).unwrap_or_else(|e| fail(&src, &format!("cannot be read: {e}")));
    let (ngf, nodes) = network_of(&src, &bytes);
    println!("cargo:rustc-env=TRAJ_FW_NGF={ngf}");
    println!("cargo:rustc-env=TRAJ_FW_NODES={nodes}");
    if std::env::var_os("CARGO_FEATURE_CORRUPT_WEIGHTS").is_some() {
        // The middle of the file is inside the weight payloads (the header is 256 bytes, the
        // table 153 x 32): a single flipped bit there leaves every header field and the weight
        // finite, so only the CRC-32 can catch it, which is the check this build exercises.
        let i = bytes.len() / 2;
        bytes[i] ^= 0x01;
    }
    std::fs::write(out.join("weights.trajw"), &bytes).expect("write weights.trajw");
}

/// The filter count and node count of the weight file `bytes` (read from `src`), after the
/// reader's full check; a file the firmware would refuse at boot fails the build instead.
fn network_of(src: &Path, bytes: &[u8]) -> (u32, u32) {
    // The reader wants 16-byte-aligned input: copy to the first aligned offset of a buffer
    // 15 bytes longer (no unsafe code).
    let mut buf = vec![0u8; bytes.len() + ALIGN - 1];
    let start = buf.as_ptr().align_offset(ALIGN).min(ALIGN - 1);
    buf[start..start + bytes.len()].copy_from_slice(bytes);
    match WeightsView::from_bytes(&buf[start..start + bytes.len()]) {
        Ok(view) => (view.header().ngf, view.header().nodes),
        Err(e) => fail(src, &format!("is not a valid weight file: {e:?}")),
    }
}

/// Ends the build with a message that names the file.
fn fail(src: &Path, why: &str) -> ! {
    eprintln!("firmware-demo: the weights {} {why}", src.display());
    std::process::exit(1)
}

//! Static checks of the firmware's linked ELF, from its disassembly (`traj_tests::call_graph`):
//!
//! - every panic site is one of those listed, with the reason it cannot be reached, in
//!   `firmware-demo/panic-sites.md`;
//! - a static bound on the stack (the deepest call chain's frames) covers the high-water mark
//!   measured under QEMU, and with the statics stays inside the RAM goal (128 KB), for the
//!   default and the conditioned build.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use traj_tests::call_graph::{self, Program};
use traj_tests::qemu::{build_firmware, build_firmware_with, have_qemu, repo_root, run_qemu};

/// The RAM goal of docs/firmware.md, bytes: statics plus stack.
const RAM_GOAL_BYTES: u64 = 128_000;

fn objdump() -> Option<std::path::PathBuf> {
    let found = call_graph::llvm_objdump();
    if found.is_none() {
        traj_test_support::missing_tool(
            "firmware_static",
            "llvm-objdump from the toolchain's llvm-tools component (`rustup component add llvm-tools`)",
        );
    }
    found
}

/// `firmware-demo/panic-sites.md`'s table: function -> panic entry -> calls.
fn listed_sites() -> BTreeMap<String, BTreeMap<String, usize>> {
    let text = std::fs::read_to_string(repo_root().join("firmware-demo/panic-sites.md")).unwrap();
    let mut sites = BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
        assert_eq!(cells.len(), 4, "a row of four cells: {line}");
        assert!(!cells[3].is_empty(), "a site without its reason: {line}");
        let calls: BTreeMap<String, usize> = cells[1]
            .trim_end_matches(" each")
            .split(", ")
            .map(|c| {
                let (entry, n) = c.rsplit_once(' ').unwrap_or_else(|| panic!("`entry count` in {line}"));
                (
                    entry.to_string(),
                    n.parse().unwrap_or_else(|_| panic!("a count in {line}")),
                )
            })
            .collect();
        for f in cells[0].split(", ") {
            sites.insert(f.trim_matches('`').to_string(), calls.clone());
        }
    }
    sites
}

/// The entry's full name for a table's short one (`panic_bounds_check`).
fn short(entry: &str) -> &str {
    entry.rsplit("::").next().unwrap_or(entry)
}

#[test]
fn every_panic_site_is_listed() {
    let Some(objdump) = objdump() else { return };
    let elf = build_firmware(&[], "static-sites");
    let program = call_graph::read(&objdump, &elf);
    let found = program.panic_sites();
    let listed = listed_sites();
    let mut problems = Vec::new();
    for (function, calls) in &found {
        let Some(allowed) = listed.get(function) else {
            problems.push(format!("{function}: not listed; its panic calls: {calls:?}"));
            continue;
        };
        for (entry, &n) in calls {
            match allowed.get(short(entry)) {
                None => problems.push(format!("{function}: calls {entry} ({n}), not listed")),
                Some(&max) if n > max => problems.push(format!("{function}: {n} calls to {entry}, {max} listed")),
                _ => {}
            }
        }
    }
    for function in listed.keys().filter(|f| !found.contains_key(*f)) {
        println!("note: {function} no longer has a panic site; remove its row");
    }
    assert!(
        problems.is_empty(),
        "panic sites not in firmware-demo/panic-sites.md (remove them, or list them with the reason they cannot be reached):\n{}",
        problems.join("\n")
    );
    // The check is not vacuous: the bounds checks the table lists are there.
    assert!(found.len() >= 10, "{found:?}");
}

/// Bytes of RAM the ELF's statics take (`.data`, `.bss`, `.uninit`).
fn statics_bytes(elf: &Path) -> u64 {
    let size = call_graph::llvm_objdump().unwrap().with_file_name("llvm-size");
    let out = std::process::Command::new(size)
        .arg("-A")
        .arg(elf)
        .output()
        .expect("llvm-size");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            matches!(f.first(), Some(&(".data" | ".bss" | ".uninit"))).then(|| f[1].parse::<u64>().unwrap())
        })
        .sum()
}

/// The whole run's stack high-water mark the firmware prints under QEMU.
fn measured_high_water(elf: &Path) -> u64 {
    let run = run_qemu(elf, Duration::from_secs(600));
    assert_eq!(run.code, Some(0), "{:?}", run.lines);
    run.lines
        .iter()
        .find_map(|l| l.strip_prefix("stack: high-water ")?.split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no high-water line in {:?}", run.lines))
}

fn check_bound(program: &Program, elf: &Path, build: &str) {
    let root = if program.functions.contains_key("Reset") {
        "Reset"
    } else {
        "__stext"
    };
    // Panic paths are left out: the sites above cannot be reached, and the handler's
    // formatting makes indirect calls that a static bound cannot follow.
    let (bound, chain) = program
        .stack_bound(root, &|f| program.is_panic_machinery(f))
        .unwrap_or_else(|e| panic!("{build}: no static bound: {e}"));
    let statics = statics_bytes(elf);
    let measured = measured_high_water(elf);
    println!(
        "{build}: static stack bound {bound} B (measured high-water {measured} B), statics {statics} B, total {} B; deepest chain: {}",
        statics + bound,
        chain
            .iter()
            .map(|f| call_graph::readable(f))
            .collect::<Vec<_>>()
            .join(" -> ")
    );
    assert!(
        bound >= measured,
        "{build}: the bound {bound} is below the measured {measured}"
    );
    assert!(
        statics + bound <= RAM_GOAL_BYTES,
        "{build}: statics {statics} + stack bound {bound} exceed the {RAM_GOAL_BYTES} B goal"
    );
}

#[test]
fn the_static_stack_bound_covers_the_measurement_and_fits_the_ram_goal() {
    let Some(objdump) = objdump() else { return };
    if !have_qemu() {
        traj_test_support::missing_tool(
            "the_static_stack_bound_covers_the_measurement_and_fits_the_ram_goal",
            "qemu-system-arm (the set-up installs qemu-system-arm)",
        );
        return;
    }
    let default = build_firmware(&[], "static-default");
    check_bound(&call_graph::read(&objdump, &default), &default, "default build");
    let conditioned = build_firmware_with(
        &[],
        &[("TRAJ_DEPART", "2005-08-15"), ("TRAJ_TOF_DAYS", "200")],
        "static-conditioned",
    );
    check_bound(
        &call_graph::read(&objdump, &conditioned),
        &conditioned,
        "conditioned build",
    );
}

//! Every panic site of the firmware's linked ELF (its disassembly, `traj_tests::call_graph`)
//! is one of those listed, with the reason it cannot be reached, in
//! `firmware-demo/panic-sites.md`. (The static stack bound is checked where the firmware runs
//! under QEMU, in `firmware_qemu.rs`, against the high-water mark of the same run.)

use std::collections::BTreeMap;

use traj_tests::call_graph;
use traj_tests::qemu::{build_firmware, repo_root};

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
    // The default build, as the QEMU tests build it (same features: no rebuild).
    let elf = build_firmware(&[], "few-step");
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

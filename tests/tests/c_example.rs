//! The C example through the C interface, bit for bit against the Rust firmware.
//!
//! `ffi/examples/c/guess.c` is built against `traj-ffi` for the host (gcc) and for the
//! Cortex-M4F (`arm-none-eabi-gcc`), run on the host and under QEMU, and its per-guess lines
//! (sampled guess: DRN, checksum, evaluations; misses; refined transfer: status, iterations,
//! DRNs, checksum) are compared, as IEEE 754 bit patterns, between the two runs and with the
//! Rust firmware's lines for the same seed and weights: the default build (three
//! unconditioned guesses) and the conditioned build for 2005-08-15 + 200 days. Every guess
//! must refine into a converged transfer. The compilers and QEMU are installed by `cargo xtask
//! setup`; without them this test fails.

use std::time::Duration;

use traj_tests::c_example::{self, bit_words};
use traj_tests::qemu::{build_firmware, build_firmware_with, run_qemu};

/// The firmware's lines for guess `j` that the C example prints too, in order.
fn per_guess(lines: &[String], count: usize) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    for j in 0..count {
        for kind in ["traj", "guess", "refine"] {
            let prefix = format!("{kind} {j}: ");
            out.extend(lines.iter().filter(|l| l.starts_with(&prefix)).map(|l| bit_words(l)));
        }
    }
    out
}

/// The C output's lines of one mode section (after `mode: <name>`, up to the next `mode:` or
/// `done:`).
fn section(text: &str, mode: &str) -> Vec<String> {
    text.lines()
        .skip_while(|l| !l.starts_with(&format!("mode: {mode}")))
        .skip(1)
        .take_while(|l| !l.starts_with("mode:") && !l.starts_with("done:"))
        .map(str::to_owned)
        .collect()
}

#[test]
fn the_c_example_on_the_m4f_matches_the_host_and_the_rust_firmware_bit_for_bit() {
    let runs = c_example::build_and_run().unwrap_or_else(|e| panic!("{e}"));
    let host: Vec<Vec<String>> = runs.host.lines().map(bit_words).collect();
    let m4f: Vec<Vec<String>> = runs.m4f.lines().map(bit_words).collect();
    assert_eq!(host, m4f, "host:\n{}\nM4F:\n{}", runs.host, runs.m4f);
    assert!(runs.m4f.lines().any(|l| l == "done: exit 0"), "{}", runs.m4f);
    let refines: Vec<&str> = runs.m4f.lines().filter(|l| l.starts_with("refine ")).collect();
    assert_eq!(refines.len(), 6, "{}", runs.m4f);
    assert!(
        refines.iter().all(|l| l.contains(": converged iterations ")),
        "{}",
        runs.m4f
    );

    let timeout = Duration::from_secs(600);
    let few_step = run_qemu(&build_firmware(&[], "c-compare-few-step"), timeout);
    assert_eq!(few_step.code, Some(0), "{:#?}", few_step.lines);
    let conditioned = run_qemu(
        &build_firmware_with(
            &[],
            &[("TRAJ_DEPART", "2005-08-15"), ("TRAJ_TOF_DAYS", "200")],
            "c-compare-conditioned",
        ),
        timeout,
    );
    assert_eq!(conditioned.code, Some(0), "{:#?}", conditioned.lines);
    for (mode, firmware) in [("few-step", &few_step.lines), ("conditioned", &conditioned.lines)] {
        let c: Vec<Vec<String>> = section(&runs.m4f, mode).iter().map(|l| bit_words(l)).collect();
        let rust = per_guess(firmware, 3);
        assert!(!c.is_empty(), "no {mode} section in\n{}", runs.m4f);
        assert_eq!(
            c, rust,
            "{mode}: the C example and the Rust firmware differ\nC:\n{}\nfirmware:\n{:#?}",
            runs.m4f, firmware
        );
    }
    println!("the C example on the M4F (QEMU mps2-an386):\n{}", runs.m4f);
    println!(
        "the C example: host and M4F agree bit for bit with the Rust firmware (6 guesses, 6 converged transfers); QEMU run {:.1} s\n{}",
        runs.m4f_seconds, runs.m4f_size
    );
}

/// The instructions and stack of each C call on the M4F (QEMU's instruction count, one
/// instruction per cycle as the estimate of time), printed as the table of
/// `docs/c-interface.md`. A measurement, not a check: `cargo xtask c-example --count`.
#[test]
#[ignore = "a measurement: run with `cargo xtask c-example --count`"]
fn per_call_costs_on_the_m4f() {
    let (costs, text) = c_example::measure_costs().unwrap_or_else(|e| panic!("{e}"));
    let baseline = costs
        .iter()
        .find(|c| c.name.starts_with("(none"))
        .map_or(0, |c| c.stack_bytes);
    let mut names: Vec<&str> = Vec::new();
    for c in &costs {
        if !names.contains(&c.name.as_str()) {
            names.push(&c.name);
        }
    }
    println!(
        "| call | calls | instructions (min) | instructions (max) | stack (bytes, max, beyond the caller's {baseline}) |"
    );
    println!("|---|---:|---:|---:|---:|");
    for name in names.iter().filter(|n| !n.starts_with("(none")) {
        let of: Vec<_> = costs.iter().filter(|c| c.name == *name).collect();
        let min = of.iter().map(|c| c.instructions).min().unwrap_or(0);
        let max = of.iter().map(|c| c.instructions).max().unwrap_or(0);
        let stack = of
            .iter()
            .map(|c| c.stack_bytes)
            .max()
            .unwrap_or(0)
            .saturating_sub(baseline);
        println!("| `{name}` | {} | {min} | {max} | {stack} |", of.len());
    }
    // Refinement cost against its Newton iterations (from the refine lines, in order).
    let iterations: Vec<u64> = text
        .lines()
        .filter(|l| l.starts_with("refine "))
        .filter_map(|l| {
            l.split_whitespace()
                .skip_while(|w| *w != "iterations")
                .nth(1)?
                .parse()
                .ok()
        })
        .collect();
    let refines: Vec<&c_example::Cost> = costs.iter().filter(|c| c.name.starts_with("traj_refine")).collect();
    assert_eq!(iterations.len(), refines.len(), "{text}");
    for (c, it) in refines.iter().zip(&iterations) {
        println!("refine: {} iterations {} instructions ({})", it, c.instructions, c.name);
    }
    assert!(costs.iter().all(|c| c.instructions > 0), "{costs:?}");
}

//! The firmware's low-thrust mode (the `low-thrust` feature of `firmware-demo`) under QEMU
//! against a host `traj-core` solve.
//!
//! The build solves pykep's case A (minimum fuel, 250 d, m0 1500 kg, T 0.6 N, Isp 3000 s) with
//! `traj_core::lowthrust::solve_from` from a stored costate guess (`firmware-demo/src/low_thrust.rs`,
//! included below, so both sides solve the same request from the same bits). The firmware runs
//! in `qemu-system-arm -machine mps2-an386 -cpu cortex-m4`; its defmt log is decoded in-process
//! (`traj_tests::qemu`) and its solution line compared with the host's (x86-64): the final mass
//! to 1e-6 relative, then every logged number's bits. The M4F's FPU is single precision only,
//! so the firmware's f64 runs in software (compiler-builtins' `__aeabi_d*`), correctly rounded
//! IEEE 754 like the host's SSE2, with the same `libm` and no fused multiply-add on either side:
//! the bits must agree. The run's static stack bound must cover its measured high-water mark and,
//! with the statics, fit the 128 KB RAM goal.
//!
//! Without `qemu-system-arm` on PATH the QEMU test fails (`TRAJ_ALLOW_SKIP=1` skips it:
//! `traj_test_support`).

use std::path::Path;
use std::time::Duration;

use traj_core::lowthrust;
use traj_test_support::missing_tool;
use traj_tests::call_graph::RAM_GOAL_BYTES;
use traj_tests::qemu::{build_firmware, have_qemu, hex, repo_root, run_qemu};

/// The firmware's low-thrust request, guess and options, compiled here from its own source.
#[path = "../../firmware-demo/src/low_thrust.rs"]
mod fw_low_thrust;

/// The low-thrust model mode's request and its guess, compiled here from its own source.
#[path = "../../firmware-demo/src/low_thrust_model.rs"]
mod fw_low_thrust_model;

/// pykep 3.0.1's best final mass for the model mode's request (MJD2000 2000.6 + 398.7 d, 60
/// random starts), kg (`tests/data/low_thrust/held_out.json`).
const PYKEP_HELD_OUT_KG: f64 = 1230.5064340612919;

/// The runs take about 3 s (case A) and 18 s (the model's guess) of QEMU; the limit only
/// catches a hung firmware on a loaded machine.
const QEMU_TIMEOUT: Duration = Duration::from_secs(600);

/// pykep 3.0.1's converged case-A final mass, kg (`tests/data/low_thrust/case_a.json`).
const PYKEP_CASE_A_KG: f64 = 1259.9008822030;

/// The final mass the firmware must reproduce, relative to the host's.
const MASS_REL_TOL: f64 = 1e-6;

/// pykep's converged case-A decision vector (`"x"` of `tests/data/low_thrust/case_a.json`).
fn pykep_case_a() -> (serde_json::Value, [f64; 8]) {
    let path = repo_root().join("tests/data/low_thrust/case_a.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    let json: serde_json::Value = serde_json::from_str(&text).expect("case_a.json is JSON");
    let x: Vec<f64> = json["x"]
        .as_array()
        .expect("an \"x\" array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    (json, x.try_into().expect("8 components"))
}

/// The stored guess's recipe (`GUESS_BITS` in `firmware-demo/src/low_thrust.rs`): component `k`
/// times `1 + PERTURBATION (-1)^k`, divided by the Euclidean length (squares summed in order).
fn perturbed(x: &[f64; 8]) -> [f64; 8] {
    let mut g: [f64; 8] =
        std::array::from_fn(|k| x[k] * (1.0 + fw_low_thrust::PERTURBATION * if k % 2 == 0 { 1.0 } else { -1.0 }));
    let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
    for v in &mut g {
        *v /= norm;
    }
    g
}

/// The stored guess is pykep's solution perturbed by the documented recipe (bit for bit), is
/// not itself a solution, and the firmware's request is the JSON's case A.
#[test]
fn the_stored_guess_is_the_perturbed_pykep_solution() {
    let (json, x) = pykep_case_a();
    let want = perturbed(&x);
    assert_eq!(
        fw_low_thrust::GUESS_BITS,
        want.map(f64::to_bits),
        "GUESS_BITS (left) is not the perturbed pykep vector (right)"
    );
    let guess = fw_low_thrust::guess();
    assert_eq!(guess[8], 0.0);
    let moved = (0..8).map(|k| (guess[k] - x[k]).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-4, "the guess is the solution ({moved:e} away)");

    let p = fw_low_thrust::case_a();
    let q = &json["problem"];
    let three = |key: &str| -> [f64; 3] {
        let v: Vec<f64> = q[key]
            .as_array()
            .unwrap_or_else(|| panic!("problem.{key}"))
            .iter()
            .map(|v| v.as_f64().expect("a number"))
            .collect();
        v.try_into().expect("3 components")
    };
    assert_eq!(
        (p.r0_m, p.v0_m_s, p.rf_m, p.vf_m_s),
        (three("r0_m"), three("v0_m_s"), three("rf_m"), three("vf_m_s"))
    );
    assert_eq!(p.tof_s, q["tof_s"].as_f64().expect("tof_s"));
    assert_eq!(
        (p.craft.m0_kg, p.craft.thrust_n, p.craft.isp_s, p.mu_m3_s2),
        (
            q["m0_kg"].as_f64().expect("m0_kg"),
            q["T_max_N"].as_f64().expect("T_max_N"),
            q["Isp_s"].as_f64().expect("Isp_s"),
            q["mu_m3_s2"].as_f64().expect("mu_m3_s2")
        )
    );
    let o = fw_low_thrust::options();
    assert_eq!((o.eps_start, o.eps_final), (1e-5, 1e-5));
}

/// The firmware's solution line (`firmware-demo/src/run_low_thrust.rs` formats the same with
/// defmt) for the host's solution `s`.
fn solution_line(s: &lowthrust::Solution) -> String {
    format!(
        "low-thrust: converged {} failure {:?} m_final_kg {:?} bits {:#018x} residual {:?} bits {:#018x} thrust_arcs {} iterations {} levels {} propagations {} steps {} rejected {} evaluations {} eps {:?} bits {:#018x} hamiltonian_drift {:?} bits {:#018x} tof_s {:?} bits {:#018x}",
        s.converged,
        s.failure,
        s.m_final_kg,
        s.m_final_kg.to_bits(),
        s.residual,
        s.residual.to_bits(),
        s.thrust_arcs,
        s.iterations,
        s.levels,
        s.propagations,
        s.integrator.steps,
        s.integrator.rejected,
        s.integrator.evaluations,
        s.eps,
        s.eps.to_bits(),
        s.hamiltonian_drift,
        s.hamiltonian_drift.to_bits(),
        s.tof_s,
        s.tof_s.to_bits()
    )
}

/// A solution line without its decimal renderings (words 6, 10, 28, 32 and 36), which defmt and
/// Rust may print differently; the bit patterns stay.
fn solution_bits(line: &str) -> Vec<String> {
    let words: Vec<String> = line.split_whitespace().map(str::to_owned).collect();
    assert_eq!(words.len(), 39, "low-thrust line format: {line:?}");
    words
        .into_iter()
        .enumerate()
        .filter(|(i, _)| ![6, 10, 28, 32, 36].contains(i))
        .map(|(_, w)| w)
        .collect()
}

/// The firmware's solution (`device_line` and its `low-thrust x:` line in `lines`) has the
/// host's bits (`host`, formatted as `host_line`), and the run logged `done`.
fn same_solution(lines: &[String], device_line: &str, host: &lowthrust::Solution, host_line: &str, done: &str) {
    assert_eq!(
        solution_bits(device_line),
        solution_bits(host_line),
        "the solution: firmware (left) and host (right) differ"
    );
    let x_line = one_line(lines, "low-thrust x: ");
    let device_x: Vec<u64> = x_line.split_whitespace().skip(2).map(hex).collect();
    let host_x: Vec<u64> = host.x[..8].iter().map(|v| v.to_bits()).collect();
    assert_eq!(
        device_x, host_x,
        "the solved costates: firmware (left) and host (right) differ"
    );
    assert!(lines.iter().any(|l| l.starts_with(done)), "the run finished");
}

/// The one line of `lines` starting with `prefix`.
fn one_line<'a>(lines: &'a [String], prefix: &str) -> &'a str {
    let found: Vec<&String> = lines.iter().filter(|l| l.starts_with(prefix)).collect();
    assert_eq!(found.len(), 1, "one {prefix:?} line expected in {lines:#?}");
    found[0]
}

/// The RAM the low-thrust model build is held to, bytes. The demo's goal of 128 KB
/// ([`RAM_GOAL_BYTES`]) does not hold for it: its sampler scratch (79,360 B for the 16 x 32
/// network with guidance) and the solver's stack (a 52 KB bound) need 136,160 B, so it is held
/// to a part with 160 KB and the docs report it as over the demo's goal.
const LOW_THRUST_MODEL_RAM_BYTES: u64 = 160_000;

/// The static stack bound of `elf` against the high-water mark its run logged, and statics
/// plus bound against `goal` bytes (`call_graph::check_stack_bound`).
fn stack_bound(elf: &Path, lines: &[String], goal: u64) {
    match traj_tests::call_graph::llvm_objdump() {
        Some(objdump) => traj_tests::call_graph::check_stack_bound(&objdump, elf, lines, "low-thrust", goal),
        None => missing_tool(
            "the static stack bound",
            "llvm-objdump from the toolchain's llvm-tools component (`rustup component add llvm-tools`)",
        ),
    }
}

/// The `low-thrust` build solves case A onboard from the stored guess: it must converge, its
/// final mass must equal the host's solve from the same start to 1e-6 relative (and pykep's to
/// 1e-3 kg), and every logged number must equal the host's bit for bit.
#[test]
fn low_thrust_firmware_matches_host() {
    if !have_qemu() {
        missing_tool(
            "low_thrust_firmware_matches_host",
            "qemu-system-arm is not on PATH (debian package qemu-system-arm)",
        );
        return;
    }
    let elf = build_firmware(&["low-thrust"], "low-thrust");
    let run = run_qemu(&elf, QEMU_TIMEOUT);
    println!("firmware (low-thrust) ran {:.2} s under QEMU; log:", run.seconds);
    for line in &run.lines {
        println!("  {line}");
    }
    assert_eq!(run.code, Some(0), "the firmware must exit 0; log: {:#?}", run.lines);
    stack_bound(&elf, &run.lines, RAM_GOAL_BYTES);

    let guess_line = one_line(&run.lines, "low-thrust guess: ");
    let logged: Vec<u64> = guess_line.split_whitespace().skip(2).map(hex).collect();
    assert_eq!(logged, fw_low_thrust::GUESS_BITS, "{guess_line}");

    let host = lowthrust::solve_from(
        &fw_low_thrust::case_a(),
        &fw_low_thrust::guess(),
        &fw_low_thrust::options(),
    )
    .expect("case A is a valid request");
    let host_line = solution_line(&host);
    let device_line = one_line(&run.lines, "low-thrust: converged ");
    println!("host: {host_line}");

    let w: Vec<&str> = device_line.split_whitespace().collect();
    assert_eq!(
        w.get(2),
        Some(&"true"),
        "the onboard solve must converge: {device_line}"
    );
    let mass = f64::from_bits(hex(w[8]));
    let rel = (mass - host.m_final_kg).abs() / host.m_final_kg;
    println!(
        "final mass: firmware {mass:?} kg ({:#018x}), host {:?} kg ({:#018x}), relative difference {rel:e}, bit for bit: {}",
        mass.to_bits(),
        host.m_final_kg,
        host.m_final_kg.to_bits(),
        mass.to_bits() == host.m_final_kg.to_bits()
    );
    assert!(host.converged, "the host solve must converge: {host_line}");
    assert!(
        rel <= MASS_REL_TOL,
        "final mass: firmware {mass} kg, host {} kg",
        host.m_final_kg
    );
    assert!(
        (mass - PYKEP_CASE_A_KG).abs() < 1e-3,
        "final mass {mass} kg against pykep's {PYKEP_CASE_A_KG}"
    );
    assert_eq!(host.thrust_arcs, 2, "case A has two thrust arcs: {host_line}");

    same_solution(
        &run.lines,
        device_line,
        &host,
        &host_line,
        "done: low-thrust solve, 2 marks",
    );
}

/// The `low-thrust-model` build samples one guess onboard from the embedded low-thrust model
/// (f16) for a held-out request and solves from it: the guess must equal the host's bit for
/// bit (the same network, sampler and noise in traj-core), the solve must converge to pykep's
/// best mass for the request to 1e-3 kg, and every logged number of the solution must equal
/// the host's.
#[test]
fn low_thrust_model_firmware_matches_host() {
    if !have_qemu() {
        missing_tool(
            "low_thrust_model_firmware_matches_host",
            "qemu-system-arm is not on PATH (debian package qemu-system-arm)",
        );
        return;
    }
    let elf = build_firmware(&["low-thrust-model"], "low-thrust-model");
    let run = run_qemu(&elf, QEMU_TIMEOUT);
    println!("firmware (low-thrust-model) ran {:.2} s under QEMU; log:", run.seconds);
    for line in &run.lines {
        println!("  {line}");
    }
    assert_eq!(run.code, Some(0), "the firmware must exit 0; log: {:#?}", run.lines);
    stack_bound(&elf, &run.lines, LOW_THRUST_MODEL_RAM_BYTES);

    // The host draws the same guess from the same f16 file.
    let bytes = traj_export::flat::AlignedBytes::copy_from(&std::fs::read(traj_models::low_thrust::F16_TRAJW).unwrap());
    let view = traj_core::weights::WeightsView::from_bytes(bytes.as_slice()).unwrap();
    let net = traj_core::nn::Ncsnv2::new(&view).unwrap();
    let problem = fw_low_thrust_model::problem().unwrap();
    let options = fw_low_thrust_model::options();
    let shooting = lowthrust::Shooting::new(&problem, options.tol).unwrap();
    let n = fw_low_thrust_model::IMAGE_LEN;
    let (mut values, mut known) = (vec![0.0f32; n], vec![false; n]);
    let (mut scratch, mut image) = (vec![0.0f32; fw_low_thrust_model::SCRATCH_LEN], vec![0.0f32; n]);
    let start = fw_low_thrust_model::draw(
        &net,
        &view.header().scaling,
        &shooting,
        &mut values,
        &mut known,
        &mut scratch,
        &mut image,
    )
    .unwrap_or_else(|e| panic!("the host's guess: {e}"));
    let guess_line = one_line(&run.lines, "low-thrust model guess: ");
    let logged: Vec<u64> = guess_line.split_whitespace().skip(3).take(8).map(hex).collect();
    let host_guess: Vec<u64> = start[..8].iter().map(|v| v.to_bits()).collect();
    assert_eq!(logged, host_guess, "the guess: firmware (left) and host (right) differ");

    let host = lowthrust::solve_from(&problem, &start, &options).unwrap();
    let host_line = solution_line(&host);
    println!("host: {host_line}");
    assert!(host.converged, "the model's guess converges on the host: {host_line}");
    assert!(
        (host.m_final_kg - PYKEP_HELD_OUT_KG).abs() < 1e-3,
        "final mass {} kg against pykep's {PYKEP_HELD_OUT_KG}",
        host.m_final_kg
    );
    let device_line = one_line(&run.lines, "low-thrust: converged ");
    same_solution(
        &run.lines,
        device_line,
        &host,
        &host_line,
        "done: low-thrust model, 3 marks",
    );
}

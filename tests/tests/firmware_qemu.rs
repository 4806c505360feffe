//! The firmware under QEMU against a host `traj-core` run, bit for bit.
//!
//! Builds `firmware-demo` (release, thumbv7em-none-eabihf; cargo runs in `firmware-demo/` so
//! its `.cargo/config.toml` applies), runs it in `qemu-system-arm -machine mps2-an386 -cpu
//! cortex-m4` with a timeout, decodes its defmt stream in-process with `defmt-decoder` and the
//! ELF's defmt table, and compares every per-trajectory record with the same computation on
//! the host: the same weights file, seed, sampler settings (the firmware's own
//! `src/config.rs`, included below) and functions. Both sides are IEEE 754 f32/f64 running
//! the same code without fused multiply-adds, so the bits must agree exactly.
//!
//! Each trajectory is then refined onboard by `traj-core`'s multiple-shooting corrector
//! (boundary (a), node times made uniform first, as `traj refine` does); the `refine` line
//! (outcome, iterations, DRN bits, checksum of the refined trajectory) must equal the host's
//! refinement of the host's trajectory, and every refinement must converge: the few-step
//! sampler (`EdmSettings::FEW_STEP`, the default build) and the full schedule (the ignored test)
//! both give usable guesses, so each CI run checks real Newton solves.
//!
//! A second build with the `corrupt-weights` feature must exit with the bad-weights code. A
//! build with the shipped f32 weights (`TRAJ_WEIGHTS`) must match the host's f32 run, and
//! builds with unreadable weights or a part too small must fail with their messages.
//! Without `qemu-system-arm` on PATH every test here fails (`cargo xtask setup` installs it);
//! `TRAJ_ALLOW_SKIP=1` skips them instead (`traj_test_support`).

use std::path::Path;
use std::time::Duration;

use traj_test_support::missing_tool;
use traj_tests::call_graph::{RAM_GOAL_BYTES, RAM_STM32F42X_BYTES};
use traj_tests::qemu::{build_firmware, build_firmware_with, failed_firmware_build, have_qemu, hex, run_qemu};

/// Whether QEMU is there for `test`; without it the test fails (or, where skipping is allowed,
/// is skipped: `traj_test_support`).
fn qemu_present(test: &str) -> bool {
    if have_qemu() {
        return true;
    }
    missing_tool(test, "qemu-system-arm is not on PATH (debian package qemu-system-arm)");
    false
}

use traj_core::conditioning;
use traj_core::constants::MU_SUN_KM3_S2;
use traj_core::corrector::{self, Boundary, TwoBody};
use traj_core::langevin;
use traj_core::metrics::{self, DEFAULT_RK, TrajectoryView};
use traj_core::nn::Ncsnv2;
use traj_core::rng::NoiseStream;
use traj_core::weights::WeightsView;

/// The firmware's run configuration (seed, trajectory count, sampler, checksum),
/// compiled here from the firmware's own source.
#[path = "../../firmware-demo/src/config.rs"]
#[allow(dead_code)]
mod fw_config;

/// `ExitCode::BadWeights` in `firmware-demo/src/exit.rs`.
const EXIT_BAD_WEIGHTS: i32 = 2;

/// `ExitCode::NonFinite`.
const EXIT_NON_FINITE: i32 = 3;

/// `ExitCode::BufferTooSmall`.
const EXIT_BUFFER_TOO_SMALL: i32 = 4;

/// `ExitCode::Other`.
const EXIT_OTHER: i32 = 5;

/// `ExitCode::Panic`.
const EXIT_PANIC: i32 = 6;

/// A reduced-schedule run must end within this. It needs about 3 s of CPU, but on a loaded
/// 2-core VM with QEMU at `nice 19` one run took 129 s of wall time, so the limit only
/// catches a hung firmware.
const QEMU_TIMEOUT: Duration = Duration::from_secs(600);

/// The same for the full schedule (one trajectory over every level: about 10 minutes of
/// CPU).
const QEMU_TIMEOUT_FULL: Duration = Duration::from_secs(1800);

/// One trajectory as both sides report it: the DRN's bits, the checksum of all 5 x n
/// values, the evaluations, and the bits of the first and last nodes (t, x, y, vx, vy).
#[derive(Debug, Default, PartialEq, Eq)]
struct Record {
    drn_bits: u64,
    checksum: u64,
    evaluations: u64,
    first: [u64; 5],
    last: [u64; 5],
}

/// Parses the firmware's `traj` lines (format in `firmware-demo/src/run.rs`).
fn parse_records(lines: &[String], count: usize) -> Vec<Record> {
    let mut records: Vec<Record> = (0..count).map(|_| Record::default()).collect();
    let mut seen = vec![[false; 3]; count];
    for line in lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        if w.first() != Some(&"traj") || w.len() < 3 {
            continue;
        }
        let j: usize = w[1]
            .trim_end_matches(':')
            .parse()
            .unwrap_or_else(|_| panic!("bad index in {line:?}"));
        assert!(j < count, "unexpected trajectory {j} in {line:?}");
        let r = &mut records[j];
        match (w[1].ends_with(':'), w[2], w.get(3).copied()) {
            // traj j: drn D bits B checksum C evaluations E
            (true, "drn", _) => {
                assert_eq!((w[4], w[6], w[8]), ("bits", "checksum", "evaluations"), "{line:?}");
                r.drn_bits = hex(w[5]);
                r.checksum = hex(w[7]);
                r.evaluations = w[9].parse().expect("evaluations");
                seen[j][0] = true;
            }
            // traj j first bits: B B B B B
            (false, which @ ("first" | "last"), Some("bits:")) => {
                let bits: Vec<u64> = w[4..9].iter().map(|s| hex(s)).collect();
                let node = if which == "first" { &mut r.first } else { &mut r.last };
                node.copy_from_slice(&bits);
                seen[j][if which == "first" { 1 } else { 2 }] = true;
            }
            _ => {}
        }
    }
    assert!(
        seen.iter().all(|s| s.iter().all(|&b| b)),
        "missing records ({seen:?}) in {lines:#?}"
    );
    records
}

/// The firmware's `refine j:` lines (format in `firmware-demo/src/run.rs`), one per trajectory.
fn refine_lines(lines: &[String], count: usize) -> Vec<String> {
    (0..count)
        .map(|j| {
            let prefix = format!("refine {j}: ");
            let found: Vec<&String> = lines.iter().filter(|l| l.starts_with(&prefix)).collect();
            assert_eq!(found.len(), 1, "one {prefix:?} line expected in {lines:#?}");
            found[0].clone()
        })
        .collect()
}

/// A `refine` line without its decimal renderings of the two DRNs (words 6 and 10), which
/// defmt and Rust may print differently; their bit patterns stay.
fn refine_bits(line: &str) -> Vec<String> {
    let words: Vec<String> = line.split_whitespace().map(str::to_owned).collect();
    assert_eq!(words.len(), 19, "refine line format: {line:?}");
    words
        .into_iter()
        .enumerate()
        .filter(|(i, _)| ![6, 10].contains(i))
        .map(|(_, w)| w)
        .collect()
}

/// The host's run of the firmware's computation, on x86-64: the score probe's log line, the
/// per-trajectory records and the per-trajectory `refine` lines.
/// The firmware's `refine` log line for trajectory `j` (firmware-demo/src/run.rs formats the
/// same with defmt, which cannot share a format string with std), `times` saying how the
/// node times were set.
fn refine_line(
    j: impl std::fmt::Display,
    result: &Result<corrector::Outcome, corrector::CorrectorError>,
    traj: &[f64],
    times: &str,
) -> String {
    let s = fw_config::summarize(result);
    format!(
        "refine {j}: {} iterations {} initial_drn {:?} bits {:#018x} drn {:?} bits {:#018x} node {} checksum {:#018x} times {times}",
        s.status,
        s.iterations,
        s.initial_drn,
        s.initial_drn.to_bits(),
        s.drn,
        s.drn.to_bits(),
        s.node,
        fw_config::checksum(traj),
    )
}

/// The host's run of the firmware's computation with the weight file `weights` (the bytes the
/// firmware embeds, 16-byte aligned): the probe line, each trajectory's record and its
/// `refine` line.
fn host_run(weights: &[u8], sampler: &fw_config::Sampler, count: u32) -> (String, Vec<Record>, Vec<String>) {
    let view = WeightsView::from_bytes(weights).expect("the embedded weights are valid");
    let h = *view.header();
    let net = Ncsnv2::new(&view).expect("build the network");
    let n = net.nodes();
    let mut scratch = vec![0f32; sampler.scratch_len(net.ngf(), n, false)];
    let mut image = vec![0f32; 6 * n];
    let mut traj = vec![0f64; 5 * n];

    // The probe, as `probe` in firmware-demo/src/run.rs.
    let mut x = vec![0f32; 6 * n];
    let mut out = vec![0f32; 6 * n];
    NoiseStream::new(fw_config::SEED, fw_config::PROBE_STREAM).fill_uniform(&mut x);
    let sigma = h.schedule.sigma(h.schedule.levels - 1).expect("levels >= 2") as f32;
    net.forward(&x, sigma, &mut scratch, &mut out).expect("forward");
    let probe = format!(
        "probe: sigma {:?} bits {:#010x} checksum {:#018x} first {:?} bits {:#010x}",
        sigma,
        sigma.to_bits(),
        fw_config::checksum_f32(&out),
        out[0],
        out[0].to_bits()
    );

    let mut work = vec![0f64; corrector::workspace_len(n)];
    let mut refined = Vec::new();
    let records = (0..count)
        .map(|j| {
            let mut stream = NoiseStream::new(fw_config::SEED, u64::from(j));
            let stats = sampler
                .sample(&net, &h.schedule, None, None, &mut stream, &mut scratch, &mut image)
                .expect("sample");
            langevin::unscale(&h.scaling, &image, &mut traj).expect("unscale");
            let drn = metrics::drn(&TrajectoryView::new(&traj, n).expect("finite"), &DEFAULT_RK).expect("drn");
            let node = |k: usize| std::array::from_fn(|row| traj[row * n + k].to_bits());
            let record = Record {
                drn_bits: drn.to_bits(),
                checksum: fw_config::checksum(&traj),
                evaluations: stats.evaluations,
                first: node(0),
                last: node(n - 1),
            };
            // The refinement, as `refine` in firmware-demo/src/run.rs.
            let uniform = traj_core::corrector::uniform_node_times(&mut traj, n);
            let result = corrector::refine(
                &TwoBody { mu: MU_SUN_KM3_S2 },
                &mut traj,
                n,
                Boundary::KeepEndpoints,
                &corrector::Settings::default(),
                &mut work,
            );
            refined.push(refine_line(j, &result, &traj, if uniform { "uniform" } else { "kept" }));
            record
        })
        .collect();
    (probe, records, refined)
}

/// The static stack bound of `elf` against the high-water mark its run logged, and statics
/// plus bound against `ram_goal_bytes` (`call_graph::check_stack_bound`).
fn stack_bound(elf: &Path, lines: &[String], build: &str, ram_goal_bytes: u64) {
    match traj_tests::call_graph::llvm_objdump() {
        Some(objdump) => traj_tests::call_graph::check_stack_bound(&objdump, elf, lines, build, ram_goal_bytes),
        None => traj_test_support::missing_tool(
            "the static stack bound",
            "llvm-objdump from the toolchain's llvm-tools component (`rustup component add llvm-tools`)",
        ),
    }
}

/// Builds the firmware with `features`, embedding the weight file `weights` (`TRAJ_WEIGHTS`;
/// `None`: the shipped f16 file) with the build variables `extra` (e.g. `TRAJ_FLASH_KIB`),
/// runs it, checks its RAM against `ram_goal_bytes`, and compares it with the host's run of the
/// same file.
fn check_against_host(
    features: &[&str],
    weights: Option<&str>,
    extra: &[(&str, &str)],
    ram_goal_bytes: u64,
    name: &str,
    full: bool,
) {
    let mut vars: Vec<(&str, &str)> = weights.map(|w| ("TRAJ_WEIGHTS", w)).into_iter().collect();
    vars.extend_from_slice(extra);
    let aligned = weights.map(|w| {
        let bytes = std::fs::read(w).unwrap_or_else(|e| panic!("read {w}: {e}"));
        traj_export::flat::AlignedBytes::copy_from(&bytes)
    });
    let weights = aligned.as_ref().map_or(traj_models::f16_bytes(), |a| a.as_slice());
    let elf = build_firmware_with(features, &vars, name);
    let run = run_qemu(&elf, if full { QEMU_TIMEOUT_FULL } else { QEMU_TIMEOUT });
    println!("firmware ({name}) ran {:.2} s under QEMU; log:", run.seconds);
    for line in &run.lines {
        println!("  {line}");
    }
    assert_eq!(run.code, Some(0), "the firmware must exit 0; log: {:#?}", run.lines);
    stack_bound(&elf, &run.lines, name, ram_goal_bytes);

    let view = WeightsView::from_bytes(weights).expect("valid weights");
    let h = view.header();
    let crc_line = format!("crc32 {:#010x},", view.crc32());
    assert!(
        run.lines
            .iter()
            .any(|l| l.starts_with("weights:") && l.contains(&crc_line)),
        "weights line with {crc_line}"
    );
    let sampler = fw_config::sampler(&h.schedule, full, false);
    let scratch = sampler.scratch_len(h.ngf as usize, h.nodes as usize, false);
    assert!(
        run.lines
            .iter()
            .any(|l| l.starts_with(&format!("scratch: {scratch} f32"))),
        "scratch line"
    );
    let evals = sampler.evaluations(&h.schedule, None);
    assert!(
        run.lines
            .iter()
            .any(|l| l.starts_with("schedule:") && l.contains(&format!("{evals} evaluations per trajectory"))),
        "schedule line with {evals} evaluations"
    );
    let count = fw_config::trajectories(full);
    assert!(
        run.lines
            .iter()
            .any(|l| l.starts_with(&format!("done: {count} trajectories"))),
        "the run finished"
    );

    let (probe, host, host_refined) = host_run(weights, &sampler, count);
    // The bit patterns must agree; the decimal renderings are compared through the bits only
    // (defmt and Rust may print a float differently).
    let bits_only = |l: &str| {
        l.split_whitespace()
            .enumerate()
            .filter(|(i, _)| ![2, 8].contains(i))
            .map(|(_, w)| w.to_owned())
            .collect::<Vec<_>>()
    };
    let device_probe = run.lines.iter().find(|l| l.starts_with("probe:")).expect("probe line");
    assert_eq!(
        bits_only(device_probe),
        bits_only(&probe),
        "score probe: firmware (left) and host (right) differ"
    );

    let device = parse_records(&run.lines, count as usize);
    for (j, (d, h)) in device.iter().zip(&host).enumerate() {
        assert_eq!(d, h, "trajectory {j}: firmware (left) and host (right) differ");
        assert_eq!(d.evaluations, evals);
    }
    let device_refined = refine_lines(&run.lines, count as usize);
    for (j, (d, h)) in device_refined.iter().zip(&host_refined).enumerate() {
        println!("host: {h}");
        assert_eq!(
            refine_bits(d),
            refine_bits(h),
            "refinement of trajectory {j}: firmware (left) and host (right) differ"
        );
        // Both schedules give good guesses: each must converge (the full schedule's sample in
        // 2 iterations on the host, DRN 1.1e-12).
        let _ = full;
        assert!(d.starts_with(&format!("refine {j}: converged ")), "{d}");
    }
}

#[test]
fn firmware_matches_host_bit_for_bit() {
    if !qemu_present("firmware_matches_host_bit_for_bit") {
        return;
    }
    check_against_host(&[], None, &[], RAM_GOAL_BYTES, "few-step", false);
}

/// Other weights embedded at build time (`TRAJ_WEIGHTS`): the shipped model's f32 file, whose
/// network reads f32 weights in place, must give the host's f32 run bit for bit.
#[test]
fn firmware_with_f32_weights_matches_host_bit_for_bit() {
    if !qemu_present("firmware_with_f32_weights_matches_host_bit_for_bit") {
        return;
    }
    check_against_host(
        &[],
        Some(traj_models::F32_TRAJW),
        &[],
        RAM_GOAL_BYTES,
        "f32-weights",
        false,
    );
}

/// Model size 2 (ngf 16): its f16 file does not fit the 1 MiB part with the program beside it,
/// so it is built for a 2 MiB part (`TRAJ_FLASH_KIB=2048`, as on an STM32F427/429); its statics
/// and stack must fit that part's 192 KiB SRAM block, and it must give the host's run bit for
/// bit, its three guesses refined onboard.
#[test]
fn firmware_with_model_size_2_matches_host_bit_for_bit() {
    if !qemu_present("firmware_with_model_size_2_matches_host_bit_for_bit") {
        return;
    }
    check_against_host(
        &[],
        Some(traj_models::size2::F16_TRAJW),
        &[("TRAJ_FLASH_KIB", "2048")],
        RAM_STM32F42X_BYTES,
        "size-2",
        false,
    );
}

/// The build refuses what it cannot embed or fit, with a message: weights that cannot be read
/// or are not a weight file, a memory size that is not one, and a part whose flash is too
/// small for the program (the linker's check against `TRAJ_FLASH_KIB`, and model size 2 on the
/// default 1 MiB).
#[test]
fn firmware_build_refuses_bad_weights_and_budgets() {
    let missing = "/nonexistent/weights.trajw";
    let err = failed_firmware_build(&[("TRAJ_WEIGHTS", missing)]);
    assert!(
        err.contains(&format!("firmware-demo: the weights {missing} cannot be read")),
        "{err}"
    );
    let err = failed_firmware_build(&[("TRAJ_WEIGHTS", traj_models::F32_ONNX)]);
    assert!(
        err.contains(&format!(
            "the weights {} is not a valid weight file",
            traj_models::F32_ONNX
        )),
        "{err}"
    );
    let err = failed_firmware_build(&[("TRAJ_RAM_KIB", "0")]);
    assert!(err.contains("TRAJ_RAM_KIB=\"0\" is not a size in KiB"), "{err}");
    let err = failed_firmware_build(&[("TRAJ_FLASH_KIB", "256")]);
    assert!(err.contains("will not fit in region 'FLASH'"), "{err}");
    // Model size 2's f16 weights (936,916 bytes) and the program overflow the 1 MiB default.
    let err = failed_firmware_build(&[("TRAJ_WEIGHTS", traj_models::size2::F16_TRAJW)]);
    assert!(err.contains("will not fit in region 'FLASH'"), "{err}");
}

/// The full schedule (every level at the header's T, one trajectory): minutes under QEMU, so not
/// part of every run: `cargo test -p traj-tests --test firmware_qemu -- --ignored`.
#[test]
#[ignore = "minutes under QEMU; run with --ignored"]
fn full_schedule_firmware_matches_host_bit_for_bit() {
    if !qemu_present("full_schedule_firmware_matches_host_bit_for_bit") {
        return;
    }
    check_against_host(&["full-schedule"], None, &[], RAM_GOAL_BYTES, "full-schedule", true);
}

#[test]
fn corrupted_weights_exit_with_the_bad_weights_code() {
    if !qemu_present("corrupted_weights_exit_with_the_bad_weights_code") {
        return;
    }
    let elf = build_firmware(&["corrupt-weights"], "corrupt-weights");
    assert_fails_with(&elf, "corrupt-weights", EXIT_BAD_WEIGHTS, "failed: Weights(");
}

/// Runs `elf` under QEMU and checks that it exits with `code` and logs a line starting with
/// `logged` (the typed failure), printing the log under `name`.
fn assert_fails_with(elf: &Path, name: &str, code: i32, logged: &str) {
    let run = run_qemu(elf, QEMU_TIMEOUT);
    for line in &run.lines {
        println!("  {name}: {line}");
    }
    assert_eq!(run.code, Some(code), "{name}: log: {:#?}", run.lines);
    assert!(
        run.lines.iter().any(|l| l.starts_with(logged)),
        "{name}: {logged:?} in {:#?}",
        run.lines
    );
}

#[test]
fn injected_faults_exit_with_their_codes() {
    if !qemu_present("injected_faults_exit_with_their_codes") {
        return;
    }
    for (feature, code, logged) in [
        ("test-small-scratch", EXIT_BUFFER_TOO_SMALL, "failed: Buffers {"),
        ("test-nonfinite", EXIT_NON_FINITE, "failed: Sample(NonFinite {"),
        ("test-bad-settings", EXIT_OTHER, "failed: Sample(Settings("),
        ("test-panic", EXIT_PANIC, "panic: "),
    ] {
        let elf = build_firmware(&[feature], feature);
        assert_fails_with(&elf, feature, code, logged);
    }
}

/// The conditioned mode's departure and time of flight in the test build (the transfer the
/// host's `traj generate` README example uses).
const COND_DEPART: &str = "2005-08-15";
const COND_TOF_DAYS: &str = "200";

/// The host's run of the conditioned firmware's computation: the known entries of
/// [`COND_DEPART`] + [`COND_TOF_DAYS`] (both ends), sampled by inpainting
/// from the polar guess with the firmware's sampler and guidance, the same noise streams; per trajectory its record, its
/// `guess` line and its `refine` line (boundary `Ephemeris`).
fn host_conditioned_run(count: u32) -> (conditioning::Condition, usize, Vec<Record>, Vec<String>, Vec<String>) {
    let view = WeightsView::from_bytes(traj_models::f16_bytes()).expect("the shipped weights are valid");
    let h = *view.header();
    let net = Ncsnv2::new(&view).expect("build the network");
    let n = net.nodes();
    let c = fw_config::condition(Some(COND_DEPART), Some(COND_TOF_DAYS))
        .expect("valid condition")
        .expect("both set");
    let mut values = vec![0f32; 6 * n];
    let mut mask = vec![false; 6 * n];
    conditioning::known_entries(&h.scaling, &c, &mut values, &mut mask).expect("known entries");
    let sampler = fw_config::sampler(&h.schedule, false, true);
    let known = sampler.known(&h.scaling, &values, &mask);
    let mut start = vec![0f32; 6 * n];
    conditioning::polar_guess(&h.scaling, &c, &mut start).expect("polar guess");
    let mut scratch = vec![0f32; sampler.scratch_len(net.ngf(), n, true)];
    let mut image = vec![0f32; 6 * n];
    let mut traj = vec![0f64; 5 * n];
    let mut work = vec![0f64; corrector::workspace_len(n)];
    let (mut records, mut guesses, mut refined) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..count {
        let mut stream = NoiseStream::new(fw_config::SEED, u64::from(j));
        let stats = sampler
            .sample(
                &net,
                &h.schedule,
                Some(&start),
                Some(known),
                &mut stream,
                &mut scratch,
                &mut image,
            )
            .expect("sample_inpainted");
        langevin::unscale(&h.scaling, &image, &mut traj).expect("unscale");
        let drn = metrics::drn(&TrajectoryView::new(&traj, n).expect("finite"), &DEFAULT_RK).expect("drn");
        let node = |k: usize| std::array::from_fn(|row| traj[row * n + k].to_bits());
        records.push(Record {
            drn_bits: drn.to_bits(),
            checksum: fw_config::checksum(&traj),
            evaluations: stats.evaluations,
            first: node(0),
            last: node(n - 1),
        });
        let (earth, mars) = fw_config::misses_km(&traj, n, &c).expect("misses");
        let tof_error = traj[n - 1] - traj[0] - c.tof_s;
        guesses.push(format!(
            "guess {j}: earth_miss_km {earth:?} bits {:#018x} mars_miss_km {mars:?} bits {:#018x} tof_error_s {tof_error:?} bits {:#018x}",
            earth.to_bits(),
            mars.to_bits(),
            tof_error.to_bits()
        ));
        // The refinement, as `refine` in firmware-demo/src/run.rs (conditioned mode).
        let result = corrector::refine(
            &TwoBody { mu: MU_SUN_KM3_S2 },
            &mut traj,
            n,
            Boundary::Ephemeris {
                depart_mjd2000: c.depart_mjd2000,
                tof_s: c.tof_s,
            },
            &corrector::Settings::default(),
            &mut work,
        );
        refined.push(refine_line(j, &result, &traj, "ephemeris"));
    }
    let known_count = mask.iter().filter(|&&k| k).count();
    (c, known_count, records, guesses, refined)
}

/// The conditioned mode: a build with `TRAJ_DEPART=2005-08-15 TRAJ_TOF_DAYS=200` samples its
/// guesses by inpainting; they must equal host `sample_inpainted` bit for bit, end within
/// 100 km of Earth and Mars, and refine (boundary `Ephemeris`) to converged transfers equal
/// to the host's refinements.
#[test]
fn conditioned_firmware_matches_host_bit_for_bit() {
    if !qemu_present("conditioned_firmware_matches_host_bit_for_bit") {
        return;
    }
    let elf = build_firmware_with(
        &[],
        &[("TRAJ_DEPART", COND_DEPART), ("TRAJ_TOF_DAYS", COND_TOF_DAYS)],
        "conditioned",
    );
    let run = run_qemu(&elf, QEMU_TIMEOUT);
    println!("firmware (conditioned) ran {:.2} s under QEMU; log:", run.seconds);
    for line in &run.lines {
        println!("  {line}");
    }
    assert_eq!(run.code, Some(0), "the firmware must exit 0; log: {:#?}", run.lines);
    stack_bound(&elf, &run.lines, "conditioned", RAM_GOAL_BYTES);

    let view = WeightsView::from_bytes(traj_models::f16_bytes()).expect("valid weights");
    let h = *view.header();
    let (ngf, n) = (h.ngf as usize, h.nodes as usize);
    let has = |prefix: &str, part: &str| run.lines.iter().any(|l| l.starts_with(prefix) && l.contains(part));
    assert!(
        has("weights:", &format!("crc32 {:#010x},", view.crc32())),
        "weights line"
    );
    let sampler = fw_config::sampler(&h.schedule, false, true);
    let scratch = sampler.scratch_len(ngf, n, true);
    assert!(
        has("scratch:", &format!("scratch: {scratch} f32 ")),
        "conditioned scratch line ({scratch} f32)"
    );
    let count = fw_config::trajectories(false);
    let (c, known_count, host, host_guesses, host_refined) = host_conditioned_run(count);

    // condition: depart D mjd2000 M bits B tof_s T bits B ends Both guidance W shift S known K of N
    let cond = run
        .lines
        .iter()
        .find(|l| l.starts_with("condition:"))
        .expect("condition line");
    let w: Vec<&str> = cond.split_whitespace().collect();
    assert_eq!(w.len(), 21, "condition line format: {cond:?}");
    assert_eq!(w[2], COND_DEPART, "{cond}");
    assert_eq!(hex(w[6]), c.depart_mjd2000.to_bits(), "departure MJD2000: {cond}");
    assert_eq!(hex(w[10]), c.tof_s.to_bits(), "time of flight: {cond}");
    let known = sampler.known(&h.scaling, &[], &[]);
    assert_eq!(
        (w[12], w[14].parse::<f32>().ok(), w[16], w[18], w[20]),
        (
            "Both",
            Some(known.guidance),
            known.shift.is_some().to_string().as_str(),
            known_count.to_string().as_str(),
            (6 * n).to_string().as_str()
        ),
        "{cond}"
    );

    let evals = sampler.evaluations(&h.schedule, Some(&known));
    assert!(
        has(
            "schedule:",
            &format!("{evals} evaluations per trajectory (few-step from the polar guess, inpainted)")
        ),
        "schedule line with {evals} evaluations"
    );
    assert!(has(&format!("done: {count} trajectories"), ""), "the run finished");

    let device = parse_records(&run.lines, count as usize);
    for (j, (d, h)) in device.iter().zip(&host).enumerate() {
        assert_eq!(d, h, "conditioned guess {j}: firmware (left) and host (right) differ");
        assert_eq!(d.evaluations, evals);
    }
    // The guess lines without their decimal renderings (words 3, 7 and 11).
    let guess_bits = |l: &str| {
        let words: Vec<String> = l.split_whitespace().map(str::to_owned).collect();
        assert_eq!(words.len(), 14, "guess line format: {l:?}");
        words
            .into_iter()
            .enumerate()
            .filter(|(i, _)| ![3, 7, 11].contains(i))
            .map(|(_, w)| w)
            .collect::<Vec<_>>()
    };
    for (j, h) in host_guesses.iter().enumerate() {
        let prefix = format!("guess {j}: ");
        let found: Vec<&String> = run.lines.iter().filter(|l| l.starts_with(&prefix)).collect();
        assert_eq!(found.len(), 1, "one {prefix:?} line expected");
        let d = found[0];
        println!("host: {h}");
        assert_eq!(
            guess_bits(d),
            guess_bits(h),
            "misses of guess {j}: firmware (left) and host (right) differ"
        );
        let w: Vec<&str> = d.split_whitespace().collect();
        let (earth, mars) = (f64::from_bits(hex(w[5])), f64::from_bits(hex(w[9])));
        assert!(
            earth < 100.0 && mars < 100.0,
            "guess {j} misses Earth by {earth} km and Mars by {mars} km: {d}"
        );
    }
    let device_refined = refine_lines(&run.lines, count as usize);
    for (j, (d, h)) in device_refined.iter().zip(&host_refined).enumerate() {
        println!("host: {h}");
        assert_eq!(
            refine_bits(d),
            refine_bits(h),
            "refinement of conditioned guess {j}: firmware (left) and host (right) differ"
        );
        assert!(d.starts_with(&format!("refine {j}: converged ")), "{d}");
    }
}

/// `ExitCode::BadCondition`.
const EXIT_BAD_CONDITION: i32 = 7;

/// A conditioned build with a date that does not parse exits with the bad-condition code
/// (a typed error, not a panic), logging the parse error.
/// The firmware's own parser of `TRAJ_TOF_DAYS` gives `str::parse`'s f64 and refuses what is
/// not a plain decimal number.
#[test]
fn the_time_of_flight_parser_agrees_with_str_parse() {
    for text in [
        "200",
        " 200 ",
        "200.5",
        "135.25",
        "0.001",
        "270",
        "7.",
        ".5",
        "123456789012.345",
    ] {
        let want: f64 = text.trim().parse().expect("a number");
        assert_eq!(
            fw_config::parse_days(text).map(f64::to_bits),
            Some(want.to_bits()),
            "{text:?}"
        );
    }
    for text in [
        "",
        ".",
        "1e2",
        "-5",
        "+5",
        "2x",
        "1.2.3",
        "1234567890123456",
        "inf",
        "NaN",
    ] {
        assert_eq!(fw_config::parse_days(text), None, "{text:?}");
    }
}

#[test]
fn bad_condition_exits_with_its_code() {
    if !qemu_present("bad_condition_exits_with_its_code") {
        return;
    }
    let elf = build_firmware_with(
        &[],
        &[("TRAJ_DEPART", "2005-13-45"), ("TRAJ_TOF_DAYS", COND_TOF_DAYS)],
        "bad-condition",
    );
    assert_fails_with(&elf, "bad-condition", EXIT_BAD_CONDITION, "failed: Condition(Date(");
}

//! The launcher's commands. Each runs [`setup::run`] first, then its cargo commands with the
//! project environment ([`env::apply`]) from the repository root.

use std::process::{Command, ExitCode, ExitStatus};
use std::time::Duration;

use crate::proc::{self, Outcome, Steps, TestCounts};
use crate::{env, paths, setup};

/// The main job's `traj` arguments; `cargo xtask main ARGS` appends ARGS.
/// The main job is `traj train-and-export` with its default preset: model size 1 in one run
/// from fresh weights (`configs/recipe-one-run-ngf8-n64.toml`), sampled, evaluated, exported.
pub const MAIN_JOB_ARGS: &[&str] = &["train-and-export"];

/// How long the firmware may run under QEMU before it counts as hung. A run needs about 3 s of
/// CPU, but one took 129 s of wall time on a loaded 2-core VM at `nice 19`.
const FIRMWARE_RUN_TIMEOUT: Duration = Duration::from_secs(600);

/// `cargo xtask setup`.
pub fn setup_only() -> Result<ExitCode, String> {
    setup::run()?;
    Ok(ExitCode::SUCCESS)
}

/// `cargo xtask main [ARGS]`: `traj MAIN_JOB_ARGS ARGS` in release.
pub fn main_job(extra: &[String]) -> Result<ExitCode, String> {
    let mut args: Vec<String> = MAIN_JOB_ARGS.iter().map(|s| s.to_string()).collect();
    args.extend_from_slice(extra);
    traj(&args)
}

/// `cargo xtask traj [ARGS]`: build the release `traj` and run it with ARGS, passing its
/// exit code through. Commands that need libtorch ([`needs_torch`]) get the set-up (the
/// PyTorch venv) and the full build; the others the inference-only build
/// (`--no-default-features`) and no PyTorch.
pub fn traj(args: &[String]) -> Result<ExitCode, String> {
    let torch = needs_torch(args);
    if torch {
        setup::run()?;
    }
    let mut cmd = cargo_in_repo();
    env::apply(&mut cmd).args(["run", "--release", "-p", "traj-host", "--bin", "traj"]);
    if !torch {
        cmd.arg("--no-default-features");
    }
    let status = proc::status(cmd.arg("--").args(args))?;
    Ok(exit_code(status))
}

/// Whether `traj ARGS` needs the libtorch build: `train`, `curve`, `train-and-export`, `export --run`,
/// `info`, `sample` with `--run` or `--engine tch`, and no command at all (`--help` lists
/// every command).
pub fn needs_torch(args: &[String]) -> bool {
    let Some(at) = args.iter().position(|a| !a.starts_with('-')) else {
        return true;
    };
    match args[at].as_str() {
        "train" | "curve" | "train-and-export" | "info" | "help" => true,
        "export" => args[at + 1..].iter().any(|a| a == "--run" || a.starts_with("--run=")),
        "sample" => {
            let rest = &args[at + 1..];
            rest.iter().enumerate().any(|(i, a)| {
                a == "--run"
                    || a.starts_with("--run=")
                    || a == "--engine=tch"
                    || (a == "--engine" && rest.get(i + 1).is_some_and(|e| e == "tch"))
            })
        }
        _ => false,
    }
}

/// `cargo xtask bench [ARGS]`: `cargo bench -p traj-core ARGS` (criterion);
/// `cargo xtask bench --peers [forward|batch|train] [--json FILE]`: the one-run peer tables,
/// `cargo bench -p traj-host --bench peers -- ...`.
pub fn bench(args: &[String]) -> Result<ExitCode, String> {
    setup::run()?;
    let mut cmd = cargo_in_repo();
    env::apply(&mut cmd);
    if args.first().map(String::as_str) == Some("--peers") {
        cmd.args(["bench", "-p", "traj-host", "--bench", "peers", "--"])
            .args(&args[1..]);
    } else {
        cmd.args(["bench", "-p", "traj-core"]).args(args);
    }
    Ok(exit_code(proc::status(&mut cmd)?))
}

/// `cargo xtask fw [ARGS]`: build firmware-demo for thumb and run it under QEMU, its defmt
/// log decoded when `defmt-print` is on PATH (ARGS go to `cargo run`, e.g. `--features
/// full-schedule`). `cargo xtask fw --count [--full]`: count the instructions per phase with
/// the QEMU plugin (`firmware-demo/tools/count-insns.sh`). `--depart YYYY-MM-DD --tof-days D`
/// (anywhere in ARGS, also with `--count`) builds the conditioned mode: they set
/// `TRAJ_DEPART` / `TRAJ_TOF_DAYS` for the build, which `firmware-demo/src/config.rs` reads
/// with `option_env!` (cargo rebuilds when they change). `--weights PATH` embeds that
/// `.trajw` file instead of the shipped model's f16 weights (`TRAJ_WEIGHTS`; the static
/// buffers follow its network's size).
pub fn fw(args: &[String]) -> Result<ExitCode, String> {
    let (vars, args) = fw_build_args(args)?;
    let args = args.as_slice();
    setup::run()?;
    if args.first().map(String::as_str) == Some("--count") {
        let script = paths::firmware().join("tools").join("count-insns.sh");
        let mut cmd = Command::new(script);
        // The script builds the firmware itself, with these variables in its environment.
        env::apply(&mut cmd)
            .envs(vars.iter().cloned())
            .env("FLOPS", forward_flops(&vars)?.to_string())
            .args(&args[1..]);
        return Ok(exit_code(proc::status(&mut cmd)?));
    }
    let mut steps = Steps::default();
    steps.run("firmware-demo: build (thumbv7em-none-eabihf, release)", || {
        firmware_build_with(&vars)
    });
    if !steps.any_failed() {
        steps.run("firmware-demo: run under QEMU", || firmware_run_with(args, &vars));
    }
    eprintln!("{}", steps.summary("cargo xtask fw"));
    Ok(if steps.any_failed() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// `cargo xtask test [ARGS]`: every test, all steps run, a summary at the end. ARGS are
/// appended to the first `cargo test` (e.g. `-- --nocapture`).
pub fn test(args: &[String]) -> Result<ExitCode, String> {
    let mut steps = Steps::default();
    steps.run("set-up", || setup::run().map(|()| Outcome::Ok));
    if steps.any_failed() {
        eprintln!("{}", steps.summary("cargo xtask test"));
        return Ok(ExitCode::FAILURE);
    }
    let mut counts = TestCounts::default();
    steps.run("cargo test --workspace --all-targets", || {
        cargo_test_step(
            &["test", "--workspace", "--all-targets", "--no-fail-fast"],
            args,
            &mut counts,
        )
    });
    steps.run("cargo test --workspace --doc", || {
        cargo_test_step(&["test", "--workspace", "--doc", "--no-fail-fast"], &[], &mut counts)
    });
    steps.run("traj without libtorch: build, generate and refine", inference_only);
    steps.run("traj-ffi: cargo test (the header is current; the C interface)", || {
        cargo_test_step(
            &["test", "--manifest-path", "ffi/Cargo.toml", "--no-fail-fast"],
            &[],
            &mut counts,
        )
    });
    steps.run("lints: rustfmt, clippy and rustdoc with warnings denied", lints);
    steps.run("traj-core for thumbv7em-none-eabihf (no_std)", || {
        cargo_step(
            &[
                "build",
                "--release",
                "-p",
                "traj-core",
                "--target",
                "thumbv7em-none-eabihf",
            ],
            &[],
        )
    });
    steps.run("firmware-demo: build (thumbv7em-none-eabihf, release)", firmware_build);
    steps.run("firmware-demo: run under QEMU", || firmware_run(&[]));
    eprintln!("{}", steps.summary("cargo xtask test"));
    // Last, on stdout, in the plain form that CI reads as the test count.
    println!("{}", counts.line());
    Ok(if steps.any_failed() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// `cargo fmt --check` and, with warnings denied, clippy (all targets) and rustdoc (no
/// dependencies) over the workspace, the inference-only `traj-host`, `firmware-demo` (with
/// its default features and with all of them: `low-thrust` compiles other modules) and
/// `traj-ffi`: every target with `unsafe` code. Every check runs; the step fails if any did.
fn lints() -> Result<Outcome, String> {
    let deny = ["--", "-D", "warnings"];
    let ffi = ["--manifest-path", "ffi/Cargo.toml"];
    // (in firmware-demo/, where its .cargo/config.toml sets the thumb target; arguments;
    // rustdoc)
    let checks: Vec<(bool, Vec<&str>, bool)> = vec![
        (false, vec!["fmt", "--all", "--check"], false),
        (true, vec!["fmt", "--check"], false),
        (
            false,
            vec!["fmt", "--check", "--manifest-path", "ffi/Cargo.toml"],
            false,
        ),
        (
            false,
            [&["clippy", "--workspace", "--all-targets"][..], &deny].concat(),
            false,
        ),
        (
            false,
            [
                &["clippy", "-p", "traj-host", "--no-default-features", "--all-targets"][..],
                &deny,
            ]
            .concat(),
            false,
        ),
        (true, [&["clippy", "--release"][..], &deny].concat(), false),
        // With every feature: the `low-thrust` build's own `main` and modules (seconds: the
        // dependencies are checked already).
        (
            true,
            [&["clippy", "--release", "--all-features"][..], &deny].concat(),
            false,
        ),
        (false, [&["clippy", "--all-targets"][..], &ffi, &deny].concat(), false),
        (false, vec!["doc", "--workspace", "--no-deps"], true),
        (true, vec!["doc", "--release", "--no-deps"], true),
        (false, [&["doc", "--no-deps"][..], &ffi].concat(), true),
    ];
    let mut failed = Vec::new();
    for (in_firmware, args, rustdoc) in checks {
        let mut cmd = if in_firmware {
            cargo_in_firmware()
        } else {
            cargo_in_repo()
        };
        env::apply(&mut cmd).args(&args);
        if rustdoc {
            cmd.env("RUSTDOCFLAGS", "-D warnings");
        }
        if let Err(e) = proc::run(&mut cmd) {
            failed.push(e);
        }
    }
    if failed.is_empty() {
        Ok(Outcome::Ok)
    } else {
        Err(failed.join("; "))
    }
}

/// `cargo xtask c-example [ARGS]`: builds the C example (`ffi/examples/c`) against `traj-ffi`
/// with gcc for the host and with arm-none-eabi-gcc for the Cortex-M4F, runs it on the host
/// and under QEMU, and fails unless both runs and the Rust firmware agree bit for bit
/// (`tests/tests/c_example.rs`). `--count`: instead, the instructions and stack of each C
/// call on the M4F (the table of `docs/c-interface.md`). Other ARGS go to the test binary.
pub fn c_example(args: &[String]) -> Result<ExitCode, String> {
    setup::run()?;
    let mut steps = Steps::default();
    let mut counts = TestCounts::default();
    let count = args.iter().any(|a| a == "--count");
    let mut extra = vec!["--nocapture".to_owned()];
    if count {
        extra.extend(["--ignored", "--exact", "per_call_costs_on_the_m4f"].map(String::from));
    }
    extra.extend(args.iter().filter(|a| *a != "--count").cloned());
    let name = if count {
        "C example: instructions and stack per call on the M4F (QEMU)"
    } else {
        "C example: host and M4F (QEMU) against the Rust firmware"
    };
    steps.run(name, || {
        cargo_test_step(
            &["test", "-p", "traj-tests", "--test", "c_example", "--"],
            &extra,
            &mut counts,
        )
    });
    eprintln!("{}", steps.summary("cargo xtask c-example"));
    Ok(if steps.any_failed() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// The inference-only `traj` (`--no-default-features`: no libtorch) builds, and runs with no
/// libtorch on its library path: `traj generate --schedule few-step --refine` must converge
/// every guess, and `traj export --weights` of the shipped f32 file must reproduce the
/// shipped ONNX byte for byte.
fn inference_only() -> Result<Outcome, String> {
    // The test profile: its dependencies are the ones `cargo test` just built.
    proc::run(env::apply(&mut cargo_in_repo()).args([
        "build",
        "-p",
        "traj-host",
        "--no-default-features",
        "--bin",
        "traj",
        "--profile",
        "test",
    ]))?;
    let traj = paths::repo_root().join("target/debug/traj");
    let out = std::env::temp_dir().join(format!("traj-inference-only-{}", std::process::id()));
    let output = Command::new(&traj)
        .env_remove("LD_LIBRARY_PATH")
        .args([
            "generate",
            "--depart",
            "2005-08-15",
            "--tof-days",
            "200",
            "--schedule",
            "few-step",
            "--count",
            "4",
            "--refine",
            "--no-plot",
            "--out",
        ])
        .arg(&out)
        .output()
        .map_err(|e| format!("{}: {e}", traj.display()))?;
    let _ = std::fs::remove_dir_all(&out);
    if !output.status.success() {
        return Err(format!(
            "the inference-only traj generate failed: {}",
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    if !text.contains("refined: 4/4 converged") {
        return Err(format!(
            "the inference-only traj generate did not refine all 4 guesses:\n{text}"
        ));
    }
    let onnx = std::env::temp_dir().join(format!("traj-inference-only-{}.onnx", std::process::id()));
    let f32_trajw = std::path::Path::new(traj_models::F32_TRAJW);
    let shipped_onnx = std::path::Path::new(traj_models::F32_ONNX);
    let output = Command::new(&traj)
        .env_remove("LD_LIBRARY_PATH")
        .args(["export", "--format", "onnx", "--dtype", "f32", "--weights"])
        .arg(f32_trajw)
        .arg("--out")
        .arg(&onnx)
        .output()
        .map_err(|e| format!("{}: {e}", traj.display()))?;
    let written = std::fs::read(&onnx);
    let _ = std::fs::remove_file(&onnx);
    if !output.status.success() {
        return Err(format!(
            "the inference-only traj export failed: {}",
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    let shipped = std::fs::read(shipped_onnx).map_err(|e| format!("{}: {e}", shipped_onnx.display()))?;
    if written.ok() != Some(shipped) {
        return Err("the inference-only traj export of the shipped f32 file differs from the shipped ONNX".to_owned());
    }
    eprintln!(
        "xtask: the inference-only traj generated and refined 4 guesses and exported the shipped ONNX with no libtorch"
    );
    Ok(Outcome::Ok)
}

/// Builds the firmware workspace. Cargo runs in `firmware-demo/` so that its own
/// `.cargo/config.toml` (target, QEMU runner) applies.
fn firmware_build() -> Result<Outcome, String> {
    firmware_build_with(&[])
}

/// [`firmware_build`] with the build-time variables `vars` set (the conditioned mode's, the
/// weights to embed).
fn firmware_build_with(vars: &[(String, String)]) -> Result<Outcome, String> {
    proc::run(
        env::apply(&mut cargo_in_firmware())
            .envs(vars.iter().cloned())
            .args(["build", "--release"]),
    )?;
    Ok(Outcome::Ok)
}

/// Runs the firmware under QEMU (the runner in `firmware-demo/.cargo/config.toml`); it must
/// exit 0 through semihosting within [`FIRMWARE_RUN_TIMEOUT`]. Its stdout is the binary defmt
/// stream: it goes to `firmware-demo/target/defmt.bin`, decoded with `defmt-print` when that
/// is installed (`cargo install defmt-print --locked`); the QEMU test decodes it in-process.
fn firmware_run(args: &[String]) -> Result<Outcome, String> {
    firmware_run_with(args, &[])
}

/// [`firmware_run`] with the build-time variables `vars` set (`cargo run` rebuilds the
/// firmware first, so it must see the same ones as the build).
fn firmware_run_with(args: &[String], vars: &[(String, String)]) -> Result<Outcome, String> {
    if !setup::have_qemu() {
        return Ok(Outcome::Skipped(
            "qemu-system-arm is not on PATH (see the set-up output)".to_owned(),
        ));
    }
    let log = paths::firmware().join("target").join("defmt.bin");
    let file = std::fs::File::create(&log).map_err(|e| format!("create {}: {e}", log.display()))?;
    let mut cmd = cargo_in_firmware();
    env::apply(&mut cmd)
        .envs(vars.iter().cloned())
        .args(["run", "--release"])
        .args(args)
        .stdout(file);
    let result = proc::run_with_timeout(&mut cmd, FIRMWARE_RUN_TIMEOUT);
    let elf = paths::firmware().join("target/thumbv7em-none-eabihf/release/firmware-demo");
    let decoded = std::fs::File::open(&log).ok().and_then(|input| {
        Command::new("defmt-print")
            .arg("-e")
            .arg(&elf)
            .stdin(input)
            .status()
            .ok()
    });
    if !decoded.is_some_and(|s| s.success()) {
        eprintln!(
            "xtask: the defmt log is in {} (decode: `defmt-print -e {} < {}`)",
            log.display(),
            elf.display(),
            log.display()
        );
    }
    result.map(|()| Outcome::Ok)
}

/// Environment variables for a build, (name, value).
type BuildVars = Vec<(String, String)>;

/// Takes the build flags out of the `fw` arguments: `--depart DATE` and `--tof-days D` (or
/// `--depart=DATE`, `--tof-days=D`) set `TRAJ_DEPART` / `TRAJ_TOF_DAYS`, `--weights PATH`
/// sets `TRAJ_WEIGHTS` (made absolute: the firmware's build script runs in its own folder).
/// Returns those variables and the other arguments. `--depart` and `--tof-days` go together;
/// their values are checked by the firmware at run time (exit code 7 when bad), the weights
/// by its build script.
fn fw_build_args(args: &[String]) -> Result<(BuildVars, Vec<String>), String> {
    let (mut depart, mut tof, mut weights, mut rest) = (None, None, None, Vec::new());
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let (flag, inline) = match a.split_once('=') {
            Some((f, v)) if ["--depart", "--tof-days", "--weights"].contains(&f) => (f, Some(v.to_owned())),
            _ => (a.as_str(), None),
        };
        let slot = match flag {
            "--depart" => &mut depart,
            "--tof-days" => &mut tof,
            "--weights" => &mut weights,
            _ => {
                rest.push(a.clone());
                continue;
            }
        };
        let value = match inline {
            Some(v) => v,
            None => it.next().cloned().ok_or_else(|| format!("fw: {flag} needs a value"))?,
        };
        *slot = Some(value);
    }
    let mut vars = match (depart, tof) {
        (None, None) => Vec::new(),
        (Some(d), Some(t)) => vec![("TRAJ_DEPART".to_owned(), d), ("TRAJ_TOF_DAYS".to_owned(), t)],
        _ => return Err("fw: --depart and --tof-days go together (the conditioned mode needs both)".to_owned()),
    };
    if let Some(w) = weights {
        let path = std::path::absolute(&w).map_err(|e| format!("fw: --weights {w}: {e}"))?;
        vars.push((WEIGHTS_VAR.to_owned(), path.display().to_string()));
    }
    Ok((vars, rest))
}

/// The firmware's build-time variable naming the weights to embed (`firmware-demo/build.rs`).
const WEIGHTS_VAR: &str = "TRAJ_WEIGHTS";

/// Dense FLOPs of one forward pass of the network in the weights the firmware embeds
/// (`TRAJ_WEIGHTS` in `vars`, else in this process's environment, else the shipped model's
/// f16 file): the count-insns script's instructions-per-FLOP divisor,
/// `traj_core::nn::Ncsnv2::dense_flops`.
fn forward_flops(vars: &[(String, String)]) -> Result<u64, String> {
    let path = vars
        .iter()
        .find(|(k, _)| k == WEIGHTS_VAR)
        .map(|(_, v)| v.clone())
        .or_else(|| std::env::var(WEIGHTS_VAR).ok())
        .unwrap_or_else(|| traj_models::F16_TRAJW.to_owned());
    let bytes = std::fs::read(&path).map_err(|e| format!("fw: read the weights {path}: {e}"))?;
    // The reader wants 16-byte-aligned input: copy to the first aligned offset.
    let align = traj_core::weights::format::ALIGN;
    let mut buf = vec![0u8; bytes.len() + align - 1];
    let start = buf.as_ptr().align_offset(align).min(align - 1);
    buf[start..start + bytes.len()].copy_from_slice(&bytes);
    let view = traj_core::weights::WeightsView::from_bytes(&buf[start..start + bytes.len()])
        .map_err(|e| format!("fw: the weights {path} are not a valid weight file: {e:?}"))?;
    let h = view.header();
    Ok(traj_core::nn::Ncsnv2::dense_flops(h.ngf, u64::from(h.nodes)))
}

/// `cargo FIXED EXTRA` (a `cargo test`) as a step, adding its test counts to `counts`.
fn cargo_test_step(fixed: &[&str], extra: &[String], counts: &mut TestCounts) -> Result<Outcome, String> {
    let mut cmd = cargo_in_repo();
    env::apply(&mut cmd).args(fixed).args(extra);
    proc::run_counting_tests(&mut cmd, counts)?;
    Ok(Outcome::Ok)
}

/// `cargo FIXED EXTRA` in the repository with the project environment, as a step.
fn cargo_step(fixed: &[&str], extra: &[String]) -> Result<Outcome, String> {
    proc::run(env::apply(&mut cargo_in_repo()).args(fixed).args(extra))?;
    Ok(Outcome::Ok)
}

fn cargo_in_repo() -> Command {
    let mut cmd = proc::cargo();
    cmd.current_dir(paths::repo_root());
    cmd
}

fn cargo_in_firmware() -> Command {
    let mut cmd = proc::cargo();
    cmd.current_dir(paths::firmware());
    cmd
}

/// The child's exit code as ours (1 when it was killed by a signal).
fn exit_code(status: ExitStatus) -> ExitCode {
    match status.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(code) => ExitCode::from(u8::try_from(code).unwrap_or(1)),
        None => ExitCode::FAILURE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fw_flags_become_build_variables() {
        let args: Vec<String> = [
            "--depart",
            "2005-08-15",
            "--features",
            "full-schedule",
            "--tof-days=200",
            "--weights",
            "/m/w.trajw",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let (vars, rest) = fw_build_args(&args).unwrap();
        assert_eq!(
            vars,
            vec![
                ("TRAJ_DEPART".to_owned(), "2005-08-15".to_owned()),
                ("TRAJ_TOF_DAYS".to_owned(), "200".to_owned()),
                ("TRAJ_WEIGHTS".to_owned(), "/m/w.trajw".to_owned())
            ]
        );
        assert_eq!(rest, vec!["--features".to_owned(), "full-schedule".to_owned()]);
        assert!(fw_build_args(&args[..2]).is_err());
        assert!(fw_build_args(&["--depart".to_owned()]).is_err());
        assert!(fw_build_args(&["--weights".to_owned()]).is_err());
        // A relative path is made absolute against the current directory.
        let (vars, _) = fw_build_args(&["--weights=w.trajw".to_owned()]).unwrap();
        let expected = std::env::current_dir().unwrap().join("w.trajw");
        assert_eq!(vars, vec![("TRAJ_WEIGHTS".to_owned(), expected.display().to_string())]);
    }

    #[test]
    fn forward_flops_are_the_embedded_networks() {
        assert_eq!(forward_flops(&[]).unwrap(), 29_073_408);
        let missing = [(WEIGHTS_VAR.to_owned(), "/nonexistent/w.trajw".to_owned())];
        assert!(forward_flops(&missing).unwrap_err().contains("/nonexistent/w.trajw"));
    }

    #[test]
    fn only_training_export_info_and_the_tch_engine_need_torch() {
        let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert!(needs_torch(&v(MAIN_JOB_ARGS)));
        assert!(needs_torch(&v(&["--json", "train", "--config", "c.toml"])));
        assert!(needs_torch(&v(&["curve", "--run", "r"])));
        assert!(needs_torch(&v(&["export", "--run", "r"])));
        assert!(needs_torch(&v(&["sample", "--run", "r", "--count", "2"])));
        assert!(needs_torch(&v(&["sample", "--engine", "tch"])));
        assert!(needs_torch(&v(&["--help"])));
        assert!(!needs_torch(&v(&[
            "generate",
            "--depart",
            "2005-08-15",
            "--tof-days",
            "200"
        ])));
        assert!(!needs_torch(&v(&[
            "sample", "--count", "10", "--engine", "batch", "--out", "s.npy"
        ])));
        assert!(!needs_torch(&v(&["--json", "refine", "--samples", "s.npy"])));
        assert!(!needs_torch(&v(&["dataset", "--nodes", "64"])));
        assert!(!needs_torch(&v(&[
            "export",
            "--weights",
            "w.trajw",
            "--format",
            "onnx",
            "--dtype",
            "f32",
            "--out",
            "m.onnx"
        ])));
    }

    #[test]
    fn main_job_is_train_and_export() {
        assert_eq!(MAIN_JOB_ARGS.first(), Some(&"train-and-export"));
    }

    /// `ffi/` and `firmware-demo/` are their own workspaces, so their manifests repeat the
    /// root's `[workspace.lints]`: the three must not drift apart.
    #[test]
    fn the_three_workspaces_have_the_same_lints() {
        let root = lint_levels("Cargo.toml", "workspace.lints");
        assert!(root.contains(&r#"clippy.undocumented_unsafe_blocks = "deny""#.to_owned()));
        for manifest in ["ffi/Cargo.toml", "firmware-demo/Cargo.toml"] {
            assert_eq!(lint_levels(manifest, "lints"), root, "{manifest}");
        }
    }

    /// `group.lint = "level"` for each line of the `[PREFIX.group]` tables of `manifest`
    /// (relative to the repository root), sorted, without comments.
    fn lint_levels(manifest: &str, prefix: &str) -> Vec<String> {
        let text = std::fs::read_to_string(paths::repo_root().join(manifest)).unwrap();
        let mut group = None;
        let mut levels = Vec::new();
        for line in text.lines().map(str::trim) {
            if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                group = header.strip_prefix(prefix).and_then(|g| g.strip_prefix('.'));
            } else if let Some(group) = group
                && !line.is_empty()
                && !line.starts_with('#')
            {
                levels.push(format!("{group}.{line}"));
            }
        }
        levels.sort();
        levels
    }
}

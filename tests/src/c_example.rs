//! The C example (`ffi/examples/c/guess.c`) built and run twice: against the `traj-ffi`
//! static library for the host (gcc, run here) and for `thumbv7em-none-eabihf`
//! (`arm-none-eabi-gcc` with newlib's semihosting `librdimon`, run under QEMU `mps2-an386`).
//! A missing compiler or QEMU is an error that names the set-up step, not a skip.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use crate::qemu::{QEMU_MACHINE, have_qemu, repo_root, run_qemu_bytes};

/// The thumb target of the M4F build.
pub const THUMB: &str = "thumbv7em-none-eabihf";

/// The example's flags for a Cortex-M4F with its single-precision FPU, hard-float ABI (the
/// ABI of `thumbv7em-none-eabihf`).
const M4F_FLAGS: &[&str] = &["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"];

/// Warnings are errors for the example on both compilers.
const C_FLAGS: &[&str] = &["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror"];

/// A C run under QEMU needs about 20 s of CPU; the limit only catches a hung program.
const QEMU_TIMEOUT: Duration = Duration::from_secs(600);

/// What the two runs printed.
pub struct Runs {
    /// The host program's stdout.
    pub host: String,
    /// The M4F program's stdout (semihosting) under QEMU.
    pub m4f: String,
    /// Wall time of the QEMU run, s.
    pub m4f_seconds: f64,
    /// Bytes of the M4F program's flash (text + data) and RAM (data + bss), from `arm-none-eabi-size`.
    pub m4f_size: String,
}

/// `ffi/`.
pub fn ffi_dir() -> PathBuf {
    repo_root().join("ffi")
}

/// Where the example's programs go: `ffi/target/c-example/`.
pub fn out_dir() -> PathBuf {
    ffi_dir().join("target").join("c-example")
}

fn run(cmd: &mut Command, what: &str) -> Result<std::process::Output, String> {
    let output = cmd.output().map_err(|e| {
        format!("{what}: cannot start {:?}: {e} (`cargo xtask setup` installs gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm)", cmd.get_program())
    })?;
    if !output.status.success() {
        return Err(format!(
            "{what} failed ({}):\n{}{}",
            output.status,
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    Ok(output)
}

/// Builds `libtraj_ffi.a` (release, `panic = "abort"`) for `target` (`None`: the host) and
/// returns its path. Cargo runs in `ffi/`, its own workspace.
pub fn build_staticlib(target: Option<&str>) -> Result<PathBuf, String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(ffi_dir())
        .args(["build", "--release", "--lib", "--target-dir", "target"]);
    if let Some(t) = target {
        cmd.args(["--target", t]);
    }
    // Variables cargo set for a calling test binary would leak into the nested build.
    for name in [
        "CARGO_MANIFEST_DIR",
        "CARGO_PKG_NAME",
        "CARGO_PRIMARY_PACKAGE",
        "CARGO_TARGET_DIR",
        "RUSTFLAGS",
    ] {
        cmd.env_remove(name);
    }
    run(&mut cmd, "cargo build of traj-ffi")?;
    let dir = match target {
        Some(t) => ffi_dir().join("target").join(t).join("release"),
        None => ffi_dir().join("target").join("release"),
    };
    Ok(dir.join("libtraj_ffi.a"))
}

/// The compiler arguments every build shares: flags, the header's folder, the embedded
/// weights (the shipped model's f16 file, as the firmware embeds it) and the sources.
fn common_args(cmd: &mut Command) {
    let c = ffi_dir().join("examples").join("c");
    let weights = Path::new(traj_models::F16_TRAJW);
    cmd.args(C_FLAGS)
        .arg("-I")
        .arg(ffi_dir().join("include"))
        .arg(format!("-DTRAJ_WEIGHTS=\"{}\"", weights.display()))
        .arg(c.join("guess.c"))
        .arg(c.join("weights.S"));
}

/// Builds the host program with gcc and returns its path.
pub fn build_host(lib: &Path) -> Result<PathBuf, String> {
    let exe = out_dir().join("guess-host");
    std::fs::create_dir_all(out_dir()).map_err(|e| format!("create {}: {e}", out_dir().display()))?;
    let mut cmd = Command::new("gcc");
    common_args(&mut cmd);
    // The system libraries that `cargo rustc -- --print native-static-libs` lists for a
    // staticlib linking std on x86_64-unknown-linux-gnu.
    cmd.arg(lib)
        .args(["-lgcc_s", "-lutil", "-lrt", "-lpthread", "-lm", "-ldl", "-lc", "-o"])
        .arg(&exe);
    run(&mut cmd, "gcc (host)")?;
    Ok(exe)
}

/// Builds the M4F program with arm-none-eabi-gcc (its start-up and linker script in
/// `ffi/examples/c/m4f/`) and returns the ELF's path; `measure`: the `TRAJ_MEASURE` variant
/// that paints the stack and marks each call.
pub fn build_m4f(lib: &Path, measure: bool) -> Result<PathBuf, String> {
    let m4f = ffi_dir().join("examples").join("c").join("m4f");
    let elf = out_dir().join(if measure {
        "guess-m4f-measure.elf"
    } else {
        "guess-m4f.elf"
    });
    std::fs::create_dir_all(out_dir()).map_err(|e| format!("create {}: {e}", out_dir().display()))?;
    let mut cmd = Command::new("arm-none-eabi-gcc");
    cmd.args(M4F_FLAGS).args(["-ffunction-sections", "-fdata-sections"]);
    if measure {
        cmd.arg("-DTRAJ_MEASURE");
    }
    common_args(&mut cmd);
    cmd.arg(m4f.join("startup.c"))
        .arg(lib)
        .args([
            "--specs=rdimon.specs",
            "-nostartfiles",
            "-Wl,--gc-sections",
            "-Wl,--no-warn-execstack",
            "-T",
        ])
        .arg(m4f.join("link.ld"))
        .args(["-lm", "-o"])
        .arg(&elf);
    run(&mut cmd, "arm-none-eabi-gcc (M4F)")?;
    Ok(elf)
}

/// Builds both programs and runs them: the host one directly, the M4F one under QEMU. Each
/// must exit 0.
pub fn build_and_run() -> Result<Runs, String> {
    let host_lib = build_staticlib(None)?;
    let thumb_lib = build_staticlib(Some(THUMB))?;
    let host_exe = build_host(&host_lib)?;
    let elf = build_m4f(&thumb_lib, false)?;
    let host = run(&mut Command::new(&host_exe), "the host C example")?;
    let size = run(Command::new("arm-none-eabi-size").arg(&elf), "arm-none-eabi-size")?;
    if !have_qemu() {
        return Err("qemu-system-arm is not on PATH (`cargo xtask setup` installs it)".to_owned());
    }
    let (code, bytes, seconds) = run_qemu_bytes(&elf, QEMU_TIMEOUT);
    let m4f = String::from_utf8_lossy(&bytes).into_owned();
    if code != Some(0) {
        return Err(format!("the M4F C example exited with {code:?} under QEMU:\n{m4f}"));
    }
    Ok(Runs {
        host: String::from_utf8_lossy(&host.stdout).into_owned(),
        m4f,
        m4f_seconds: seconds,
        m4f_size: String::from_utf8_lossy(&size.stdout).into_owned(),
    })
}

/// The words of a log line that must agree bit for bit: everything but the decimal
/// renderings of floating-point values (C's `%.17g` and the firmware's defmt print the same
/// bits differently), which are followed by their `bits 0x...` anyway.
pub fn bit_words(line: &str) -> Vec<String> {
    line.split_whitespace()
        .filter(|w| w.starts_with("0x") || w.parse::<f64>().is_err() || w.parse::<i64>().is_ok())
        .map(str::to_owned)
        .collect()
}

/// One traj_* call of the measuring run: its name, the instructions between its two marks,
/// and the stack high-water mark during it (bytes from the top of RAM, the example's own
/// frame included).
#[derive(Clone, Debug)]
pub struct Cost {
    /// The function called.
    pub name: String,
    /// Instructions executed by the call (QEMU TCG plugin count).
    pub instructions: u64,
    /// Deepest stack during the call, bytes.
    pub stack_bytes: u64,
}

/// Runs the `TRAJ_MEASURE` build of the M4F program under QEMU with the instruction-counting
/// plugin (`firmware-demo/tools/insn-count.c`, built here with gcc), and returns each call's
/// cost in order and the program's output.
pub fn measure_costs() -> Result<(Vec<Cost>, String), String> {
    let lib = build_staticlib(Some(THUMB))?;
    let elf = build_m4f(&lib, true)?;
    let plugin = out_dir().join("insn-count.so");
    let source = repo_root().join("firmware-demo").join("tools").join("insn-count.c");
    run(
        Command::new("gcc")
            .args(["-shared", "-fPIC", "-O2", "-Wall", "-o"])
            .arg(&plugin)
            .arg(&source),
        "gcc (QEMU plugin)",
    )?;
    let nm = run(Command::new("arm-none-eabi-nm").arg(&elf), "arm-none-eabi-nm")?;
    let nm = String::from_utf8_lossy(&nm.stdout);
    let mark = nm
        .lines()
        .find_map(|l| l.strip_suffix(" T traj_example_mark").map(str::to_owned))
        .ok_or("no traj_example_mark symbol in the measuring build")?;
    let output = run(
        Command::new("qemu-system-arm")
            .args(QEMU_MACHINE)
            .arg("-plugin")
            .arg(format!("{},mark=0x{mark}", plugin.display()))
            .args(["-d", "plugin", "-kernel"])
            .arg(&elf),
        "qemu-system-arm (measuring build)",
    )?;
    let text = String::from_utf8_lossy(&output.stdout).into_owned();
    let marks: Vec<u64> = String::from_utf8_lossy(&output.stderr)
        .lines()
        .filter_map(|l| l.strip_prefix("mark "))
        .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
        .collect();
    let calls: Vec<(String, u64)> = text
        .lines()
        .filter_map(|l| l.strip_prefix("cost "))
        .filter_map(|l| {
            let (name, rest) = l.split_once(": stack ")?;
            Some((name.to_owned(), rest.strip_suffix(" bytes")?.parse().ok()?))
        })
        .collect();
    if marks.len() != 2 * calls.len() || calls.is_empty() {
        return Err(format!(
            "{} marks for {} measured calls:\n{text}",
            marks.len(),
            calls.len()
        ));
    }
    let costs = calls
        .into_iter()
        .zip(marks.chunks_exact(2))
        .map(|((name, stack_bytes), m)| Cost {
            name,
            instructions: m[1].saturating_sub(m[0]),
            stack_bytes,
        })
        .collect();
    Ok((costs, text))
}

//! The bad-input table (docs/bad-input.md), one test per row: `traj` given what a user gets
//! wrong (missing and unreadable files, a wrong dtype or shape, NaN and infinite values,
//! truncated and corrupted weight files, dates and times of flight out of range, an output
//! folder that cannot be written, a full disk, Ctrl-C in the middle of a long command) ends with
//! one `error: ...` line and exit status 2, writes no output file (and no temporary one), and
//! leaves a file that was there before unchanged. Training's rows (checkpoints, `--resume`) are
//! in tests/train.rs.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use traj_core::conditioning::polar_state;
use traj_core::ephemeris::{self, Body};
use traj_host::npy;

fn traj(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .output()
        .expect("run traj")
}

/// A fresh, empty folder for one test.
fn temp_dir(name: &str) -> PathBuf {
    traj_test_support::scratch_dir(&format!("bad-{name}"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Exit status 2, no panic, and stderr ending in exactly one `error: ` line that contains
/// `needle`. Returns that line.
#[track_caller]
fn fails_with(out: &Output, needle: &str) -> String {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "exit status; stderr:\n{err}");
    assert!(!err.contains("panicked"), "a panic:\n{err}");
    let last = err.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("");
    assert!(
        last.starts_with("error: "),
        "the last line is not an error line:\n{err}"
    );
    assert_eq!(
        err.lines().filter(|l| l.starts_with("error")).count(),
        1,
        "more than one error line:\n{err}"
    );
    assert!(last.contains(needle), "{needle:?} not in the error line: {last}");
    assert!(
        out.stdout.is_empty(),
        "stdout on an error: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    last.to_string()
}

/// The names in `dir` (recursively), sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut names = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            names.push(p.strip_prefix(dir).unwrap().to_string_lossy().into_owned());
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
    names.sort();
    names
}

/// The polar-interpolation guess for 2005-08-15 + 200 d at 64 nodes, `[5, 64]`: a guess the
/// corrector converges in a few iterations.
fn polar_guess() -> Vec<f64> {
    let (depart, tof_s) = (2053.0, 200.0 * 86_400.0);
    let r1 = ephemeris::state(Body::Earth, depart).unwrap().planar_km().r;
    let r2 = ephemeris::state(Body::Mars, depart + 200.0).unwrap().planar_km().r;
    let mut t = vec![0.0; 5 * 64];
    for k in 0..64 {
        let f = k as f64 / 63.0;
        let p = polar_state(r1, r2, tof_s, f);
        for (row, v) in [f * tof_s, p.r.x, p.r.y, p.v.x, p.v.y].into_iter().enumerate() {
            t[row * 64 + k] = v;
        }
    }
    t
}

/// `count` copies of the polar guess as a trajectories file.
fn guesses_file(dir: &Path, count: usize) -> PathBuf {
    let one = polar_guess();
    let data: Vec<f64> = (0..count).flat_map(|_| one.iter().copied()).collect();
    let path = dir.join("guesses.npy");
    npy::write_f64(&path, &[count, 5, 64], &data).unwrap();
    path
}

#[test]
fn missing_and_unreadable_inputs() {
    let dir = temp_dir("missing");
    let missing = dir.join("missing.npy");
    fails_with(&traj(&["drn", "--input", s(&missing)]), "No such file");
    fails_with(
        &traj(&["evaluate", "--samples", s(&missing), "--no-plot"]),
        "No such file",
    );
    fails_with(
        &traj(&["refine", "--samples", s(&missing), "--no-plot"]),
        "No such file",
    );
    fails_with(
        &traj(&[
            "sample",
            "--engine",
            "core",
            "--weights",
            s(&missing),
            "--count",
            "1",
            "--out",
            s(&dir.join("o.npy")),
        ]),
        "No such file",
    );
    fails_with(
        &traj(&[
            "generate",
            "--depart",
            "2005-08-15",
            "--tof-days",
            "200",
            "--weights",
            s(&missing),
            "--out",
            s(&dir.join("g")),
        ]),
        "No such file",
    );
    fails_with(
        &traj(&[
            "export",
            "--weights",
            s(&missing),
            "--format",
            "onnx",
            "--out",
            s(&dir.join("o.onnx")),
        ]),
        "No such file",
    );
    // A folder where a file is expected (permissions: `a_file_without_read_permission`).
    fails_with(&traj(&["drn", "--input", s(&dir)]), "Is a directory");
    fails_with(
        &traj(&[
            "sample",
            "--engine",
            "core",
            "--weights",
            s(&dir),
            "--count",
            "1",
            "--out",
            s(&dir.join("o.npy")),
        ]),
        "Is a directory",
    );
    assert!(listing(&dir).is_empty(), "{:?}", listing(&dir));
}

#[test]
fn argument_errors_are_one_line() {
    fails_with(&traj(&["sample", "--count", "1"]), "--out <OUT>");
    fails_with(&traj(&["sample", "--cuont", "1", "--out", "x.npy"]), "--cuont");
    fails_with(
        &traj(&["generate", "--depart", "2005-08-15", "--tof-days", "two hundred"]),
        "--tof-days",
    );
    fails_with(
        &traj(&["ephem", "--body", "jupiter", "--date", "2005-01-01"]),
        "jupiter",
    );
}

/// Runs `traj args` as a user who cannot read a `chmod 000` file: this one if it is not root,
/// `nobody` (through util-linux's `setpriv`) if it is, since root reads every file.
fn traj_unprivileged(args: &[&str]) -> Option<Output> {
    let uid = Command::new("id").arg("-u").output().expect("id -u");
    if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
        return Some(traj(args));
    }
    let mut cmd = Command::new("setpriv");
    cmd.args([
        "--reuid=65534",
        "--regid=65534",
        "--clear-groups",
        env!("CARGO_BIN_EXE_traj"),
    ])
    .args(args);
    cmd.output().ok()
}

#[test]
fn a_file_without_read_permission() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("perm");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let secret = guesses_file(&dir, 1);
    std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o000)).unwrap();
    let Some(o) = traj_unprivileged(&["drn", "--input", s(&secret)]) else {
        traj_test_support::missing_tool("a_file_without_read_permission", "setpriv (util-linux), to drop root");
        return;
    };
    fails_with(&o, "Permission denied");
}

#[test]
fn a_wrong_dtype_shape_or_truncated_npy() {
    let dir = temp_dir("npy");
    let ints = dir.join("ints.npy");
    npy::write(&ints, &[2, 5, 64], &vec![0i64; 640]).unwrap();
    let shape = dir.join("shape.npy");
    npy::write_f64(&shape, &[2, 4, 64], &[0.0; 512]).unwrap();
    let empty = dir.join("empty.npy");
    npy::write_f64(&empty, &[0, 5, 64], &[]).unwrap();
    let good = guesses_file(&dir, 2);
    let truncated = dir.join("truncated.npy");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() - 8]).unwrap();
    let header_only = dir.join("header.npy");
    std::fs::write(&header_only, &bytes[..20]).unwrap();
    for cmd in ["drn", "evaluate", "refine"] {
        let flag = if cmd == "drn" { "--input" } else { "--samples" };
        let run = |p: &Path| {
            let mut args = vec![cmd, flag, s(p)];
            if cmd != "drn" {
                args.push("--no-plot");
            }
            traj(&args)
        };
        fails_with(&run(&ints), "<i8");
        fails_with(&run(&shape), "expected shape [B, 5, n]");
        fails_with(&run(&empty), "expected shape [B, 5, n] with B >= 1");
        fails_with(&run(&truncated), "data");
        fails_with(&run(&header_only), "header");
    }
}

#[test]
fn nan_and_infinite_values() {
    let dir = temp_dir("nan");
    let good = polar_guess();
    for (name, value, row, node) in [
        ("nan", f64::NAN, 1, 3),
        ("inf", f64::INFINITY, 3, 5),
        ("-inf", f64::NEG_INFINITY, 0, 63),
    ] {
        let mut data = [good.clone(), good.clone()].concat();
        data[5 * 64 + row * 64 + node] = value;
        let path = dir.join(format!("{name}.npy"));
        npy::write_f64(&path, &[2, 5, 64], &data).unwrap();
        let want = format!(
            "trajectory 1 has the value {value} in row {} at node {node}",
            ["t", "x", "y", "vx", "vy"][row]
        );
        fails_with(&traj(&["drn", "--input", s(&path)]), &want);
        let out = dir.join(format!("{name}-out"));
        fails_with(
            &traj(&["evaluate", "--samples", s(&path), "--no-plot", "--out", s(&out)]),
            &want,
        );
        fails_with(
            &traj(&["refine", "--samples", s(&path), "--no-plot", "--out", s(&out)]),
            &want,
        );
        assert!(!out.exists());
    }
    // A NaN or infinite number on the command line.
    for v in ["nan", "inf", "-1", "0"] {
        fails_with(
            &traj(&["generate", "--depart", "2005-08-15", "--tof-days", v]),
            "--tof-days",
        );
    }
    fails_with(
        &traj(&["lambert", "--r1-m", "1e11,nan", "--r2-m", "0,2e11", "--tof-s", "1e7"]),
        "not a finite number",
    );
}

#[test]
fn truncated_and_corrupted_weight_files() {
    let dir = temp_dir("weights");
    let good = std::fs::read(traj_models::F16_TRAJW).unwrap();
    let truncated = dir.join("truncated.trajw");
    std::fs::write(&truncated, &good[..good.len() / 2]).unwrap();
    let flipped = dir.join("flipped.trajw");
    let mut bad = good.clone();
    bad[good.len() / 2] ^= 0x10;
    std::fs::write(&flipped, &bad).unwrap();
    let not_weights = dir.join("not.trajw");
    std::fs::write(&not_weights, b"this is not a weight file").unwrap();
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    for (path, needle) in [
        (&truncated, "not a valid weight file"),
        (&flipped, "CRC"),
        (&not_weights, "magic"),
    ] {
        let o = s(&out);
        fails_with(
            &traj(&[
                "sample",
                "--engine",
                "core",
                "--weights",
                s(path),
                "--count",
                "1",
                "--out",
                &format!("{o}/s.npy"),
            ]),
            needle,
        );
        fails_with(
            &traj(&[
                "generate",
                "--depart",
                "2005-08-15",
                "--tof-days",
                "200",
                "--weights",
                s(path),
                "--out",
                &format!("{o}/g"),
            ]),
            needle,
        );
        fails_with(
            &traj(&[
                "export",
                "--weights",
                s(path),
                "--format",
                "onnx",
                "--out",
                &format!("{o}/w.onnx"),
            ]),
            needle,
        );
    }
    assert!(listing(&out).is_empty(), "{:?}", listing(&out));
}

#[test]
fn dates_and_times_of_flight_out_of_range() {
    let dir = temp_dir("dates");
    let out = s(&dir);
    fails_with(
        &traj(&["ephem", "--body", "mars", "--date", "2100-01-01"]),
        "outside 1800-01-01..2050-01-01",
    );
    fails_with(
        &traj(&["ephem", "--body", "mars", "--mjd2000", "-80000"]),
        "outside 1800-01-01..2050-01-01",
    );
    fails_with(
        &traj(&["ephem", "--body", "mars", "--date", "2005-02-30"]),
        "out of range",
    );
    fails_with(&traj(&["ephem", "--body", "mars", "--date", "next tuesday"]), "--date");
    fails_with(
        &traj(&["generate", "--depart", "1700-01-01", "--tof-days", "200", "--out", out]),
        "outside 1800",
    );
    // The arrival is past the ephemeris's end.
    fails_with(
        &traj(&["generate", "--depart", "2049-12-01", "--tof-days", "200", "--out", out]),
        "outside 1800",
    );
    // Longer than the model's time row can represent.
    fails_with(
        &traj(&["generate", "--depart", "2005-08-15", "--tof-days", "5000", "--out", out]),
        "time scale",
    );
    fails_with(
        &traj(&[
            "refine",
            "--samples",
            s(&guesses_file(&dir, 1)),
            "--depart",
            "2100-01-01",
            "--tof-days",
            "200",
            "--no-plot",
        ]),
        "outside 1800",
    );
    assert_eq!(listing(&dir), ["guesses.npy"]);
}

#[test]
fn an_output_folder_that_cannot_be_written() {
    let dir = temp_dir("unwritable");
    let file = dir.join("a-file");
    std::fs::write(&file, b"keep me").unwrap();
    let under = file.join("out");
    let guesses = guesses_file(&dir, 1);
    fails_with(
        &traj(&[
            "dataset",
            "--nodes",
            "16",
            "--out",
            s(&under),
            "--no-plot",
            "--no-verify",
        ]),
        "a-file",
    );
    fails_with(
        &traj(&[
            "sample",
            "--engine",
            "core",
            "--sampler",
            "few-step",
            "--count",
            "1",
            "--out",
            s(&under.join("s.npy")),
        ]),
        "a-file",
    );
    fails_with(
        &traj(&[
            "generate",
            "--depart",
            "2005-08-15",
            "--tof-days",
            "200",
            "--schedule",
            "few-step",
            "--count",
            "1",
            "--no-plot",
            "--out",
            s(&under),
        ]),
        "a-file",
    );
    fails_with(
        &traj(&[
            "refine",
            "--samples",
            s(&guesses),
            "--no-plot",
            "--no-baselines",
            "--out",
            s(&under),
        ]),
        "a-file",
    );
    fails_with(
        &traj(&[
            "export",
            "--weights",
            traj_models::F32_TRAJW,
            "--format",
            "flat",
            "--dtype",
            "f16",
            "--out",
            s(&under.join("w.trajw")),
        ]),
        "a-file",
    );
    // A file output whose folder does not exist: refused before sampling (files get no
    // folders created for them).
    let o = traj(&[
        "sample",
        "--engine",
        "core",
        "--count",
        "1",
        "--out",
        s(&dir.join("nodir/s.npy")),
    ]);
    let line = fails_with(&o, "does not exist");
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("samples,"),
        "it sampled first: {line}"
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
    assert_eq!(listing(&dir), ["a-file", "guesses.npy"]);
}

/// Runs `script` as root in a mount namespace of its own (`unshare`), where it can mount a
/// tmpfs that no other process sees and that disappears with it; `None` if `unshare` or the
/// mount is not available.
fn in_mount_namespace(script: &str) -> Option<Output> {
    let probe = Command::new("unshare")
        .args([
            "--user",
            "--map-root-user",
            "--mount",
            "sh",
            "-c",
            "mount -t tmpfs -o size=64k tmpfs /tmp && true",
        ])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        return None;
    }
    Some(
        Command::new("unshare")
            .args(["--user", "--map-root-user", "--mount", "sh", "-c", script])
            .output()
            .expect("unshare"),
    )
}

/// Runs `traj` with `args` (where `{mnt}` stands for the mount point) on a tmpfs of `size`
/// that first holds `files` (name, contents), in a mount namespace of its own. Returns the
/// error line after checking exit status 2 and that it reports the full disk, with the whole
/// stderr and, after the run, the folder's listing followed by the contents of each of
/// `files`. `None` when `unshare` or the mount is not available.
fn on_a_full_disk(size: &str, files: &[(&str, &str)], args: &str) -> Option<(String, String, Vec<String>)> {
    let dir = temp_dir(&format!("full-{size}"));
    let (mnt, report) = (dir.join("mnt"), dir.join("report"));
    std::fs::create_dir_all(&mnt).unwrap();
    let (mnt, report) = (s(&mnt), s(&report));
    let mut script = format!("set -u\nmount -t tmpfs -o size={size} tmpfs \"{mnt}\" || exit 90\n");
    for (name, contents) in files {
        script += &format!("printf '{contents}' > \"{mnt}/{name}\"\n");
    }
    let args = args.replace("{mnt}", mnt);
    script += &format!(
        "\"{}\" {args} 2> \"{report}.stderr\"\necho \"status $?\" > \"{report}\"\nls -A \"{mnt}\" >> \"{report}\"\n",
        env!("CARGO_BIN_EXE_traj")
    );
    for (name, _) in files {
        script += &format!("cat \"{mnt}/{name}\" >> \"{report}\"; echo >> \"{report}\"\n");
    }
    let o = in_mount_namespace(&script)?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(report).unwrap();
    let err = std::fs::read_to_string(format!("{report}.stderr")).unwrap();
    assert_eq!(text.lines().next(), Some("status 2"), "{text}\n{err}");
    let last = err
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .to_string();
    assert!(
        last.starts_with("error: ") && last.contains("No space left on device"),
        "{err}"
    );
    Some((last, err, text.lines().skip(1).map(str::to_string).collect()))
}

/// What a test without `unshare` or the mount does.
fn no_mount_namespace(test: &str) {
    traj_test_support::missing_tool(
        test,
        "`unshare --user --map-root-user --mount` and a tmpfs mount (util-linux, user namespaces)",
    );
}

#[test]
fn a_full_disk_leaves_the_old_file_and_no_temporary_one() {
    // A 64 KiB tmpfs that already holds a result; `traj sample` of 200 samples (256 KB) must
    // fail on it and leave that result as it was.
    let Some((_, err, after)) = on_a_full_disk(
        "64k",
        &[("samples.npy", "an earlier result")],
        "sample --engine core --sampler few-step --count 200 --out {mnt}/samples.npy",
    ) else {
        return no_mount_namespace("a_full_disk_leaves_the_old_file_and_no_temporary_one");
    };
    assert_eq!(err.lines().filter(|l| l.starts_with("error")).count(), 1, "{err}");
    // Only the old file, unchanged: no temporary file left behind.
    assert_eq!(after, ["samples.npy", "an earlier result"]);
}

#[test]
fn a_full_disk_in_a_command_with_several_outputs_changes_none_of_them() {
    // `traj dataset --nodes 16` writes trajectories.npy (16.7 MB), then scaled.npy (10.0 MB) and
    // meta.json: on a 20 MiB tmpfs the first fits and the second does not. The earlier set must
    // stay whole: no new trajectories.npy beside the old scaled.npy.
    let Some((_, _, after)) = on_a_full_disk(
        "20m",
        &[
            ("trajectories.npy", "old trajectories.npy"),
            ("scaled.npy", "old scaled.npy"),
            ("meta.json", "old meta.json"),
        ],
        "dataset --nodes 16 --no-verify --no-plot --out {mnt}",
    ) else {
        return no_mount_namespace("a_full_disk_in_a_command_with_several_outputs_changes_none_of_them");
    };
    assert_eq!(
        after,
        [
            "meta.json",
            "scaled.npy",
            "trajectories.npy",
            "old trajectories.npy",
            "old scaled.npy",
            "old meta.json"
        ]
    );
}

/// Starts `traj args`, waits for a stderr line containing `started`, sends SIGINT, and returns
/// the output; the command must still have been working (the test fails if it finished first).
fn interrupt(args: &[&str], started: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_traj"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run traj");
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    let t0 = Instant::now();
    loop {
        let mut line = String::new();
        let n = err.read_line(&mut line).unwrap();
        assert!(n > 0, "traj ended before {started:?}:\n{seen}");
        seen.push_str(&line);
        if line.contains(started) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "no {started:?} line:\n{seen}");
    }
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let out = child.wait_with_output().unwrap();
    Output {
        status: out.status,
        stdout: out.stdout,
        stderr: (seen + &rest).into_bytes(),
    }
}

#[test]
fn ctrl_c_stops_each_long_command_without_writing() {
    let dir = temp_dir("ctrl-c");
    let keep = dir.join("keep");
    std::fs::create_dir_all(&keep).unwrap();
    let before = keep.join("samples.npy");
    std::fs::write(&before, b"an earlier result").unwrap();
    let guesses = guesses_file(&dir, 20_000);

    // Sampling: 1,000 full-schedule samples take minutes; the first Ctrl-C stops the threads
    // between samples.
    let o = interrupt(
        &[
            "sample",
            "--engine",
            "core",
            "--sampler",
            "langevin",
            "--count",
            "1000",
            "--out",
            s(&before),
        ],
        "sampling 1000",
    );
    fails_with(&o, "interrupted (Ctrl-C)");
    let o = interrupt(
        &[
            "generate",
            "--depart",
            "2005-08-15",
            "--tof-days",
            "200",
            "--schedule",
            "few-step",
            "--count",
            "20000",
            "--out",
            s(&keep.join("g")),
        ],
        "generating 20000",
    );
    fails_with(&o, "interrupted (Ctrl-C)");
    let o = interrupt(
        &[
            "refine",
            "--samples",
            s(&guesses),
            "--no-baselines",
            "--no-plot",
            "--out",
            s(&keep.join("r")),
        ],
        "diffusion: 100/",
    );
    fails_with(&o, "interrupted (Ctrl-C)");
    let o = interrupt(&["dataset", "--nodes", "64", "--out", s(&keep.join("d"))], "dataset:");
    fails_with(&o, "interrupted (Ctrl-C)");
    assert_eq!(std::fs::read(&before).unwrap(), b"an earlier result");
    assert_eq!(listing(&keep), ["samples.npy"]);
}

/// A valid weight file of the low-thrust family (ngf 2, 8 nodes, zero weights).
fn low_thrust_weights(dir: &Path) -> PathBuf {
    use traj_core::weights::{Architecture, Family, Header, LAYOUT, Range, Scaling, Schedule};
    let header = Header {
        architecture: Architecture::Ncsnv2,
        family: Family::LowThrust,
        ngf: 2,
        channels: 1,
        rows: 16,
        nodes: 8,
        schedule: Schedule {
            sigma_max: 7.0,
            sigma_min: 0.001,
            levels: 10,
            steps_per_level: 1,
            eps: 1e-7,
            denoise: true,
        },
        scaling: Scaling {
            t_max_s: 4.32e7,
            ranges: [Range { min: 0.0, max: 1.0 }; 5],
        },
        train_steps: 0,
        window: None,
    };
    let tensors: Vec<traj_export::NamedTensor> = LAYOUT
        .iter()
        .map(|e| {
            let shape: Vec<usize> = e.shape(2).unwrap().dims().iter().map(|&d| d as usize).collect();
            traj_export::NamedTensor {
                name: e.name().to_string(),
                data: vec![0.0; shape.iter().product()],
                shape,
            }
        })
        .collect();
    let bytes = traj_export::flat::write(&header, &tensors, traj_export::flat::Dtype::F32).unwrap();
    let path = dir.join("low-thrust.trajw");
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn a_model_of_another_family_is_refused_naming_both() {
    let dir = temp_dir("family");
    let w = low_thrust_weights(&dir);
    let out_npy = dir.join("samples.npy");
    let needle = "the model is of the low-thrust family; this needs a ballistic planar model";
    fails_with(
        &traj(&["sample", "--weights", s(&w), "--count", "1", "--out", s(&out_npy)]),
        needle,
    );
    fails_with(
        &traj(&[
            "generate",
            "--weights",
            s(&w),
            "--depart",
            "2005-08-15",
            "--tof-days",
            "200",
        ]),
        needle,
    );
    assert!(!out_npy.exists(), "nothing written");
    // The library says the same: traj-core's facade samples ballistic trajectories only.
    let bytes = traj_export::flat::AlignedBytes::copy_from(&std::fs::read(&w).unwrap());
    let model = traj_core::Model::from_bytes(bytes.as_slice()).unwrap();
    assert_eq!(model.family(), traj_core::family::Family::LowThrust);
    let mut scratch = vec![0.0f32; traj_core::Sampler::<8>::scratch_len(traj_core::Method::FewStep, 2)];
    let err = traj_core::Sampler::<8>::new(&model, traj_core::Method::FewStep, &mut scratch).unwrap_err();
    assert_eq!(
        err,
        traj_core::Error::Family(traj_core::family::WrongFamily {
            expected: traj_core::family::Family::BallisticPlanar,
            found: traj_core::family::Family::LowThrust,
        })
    );
}

#[test]
fn train_and_export_names_the_family_it_needs() {
    let dir = temp_dir("tae-family");
    // A ballistic recipe given for the low-thrust family.
    let recipe = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/recipe-smoke.toml");
    fails_with(
        &traj(&[
            "train-and-export",
            "--family",
            "low-thrust",
            "--recipe",
            s(&recipe),
            "--out",
            s(&dir.join("out")),
        ]),
        "the recipe is for the ballistic planar family; --family names the low-thrust family",
    );
    assert!(!dir.join("out").exists(), "nothing written");
    // A low-thrust dataset given to the ballistic chain.
    let ds = dir.join("ds");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::write(ds.join("meta.json"), br#"{"family": "low-thrust", "nodes": 32}"#).unwrap();
    fails_with(
        &traj(&[
            "train-and-export",
            "--preset",
            "smoke",
            "--dataset",
            s(&ds),
            "--out",
            s(&dir.join("out2")),
        ]),
        "a dataset of the low-thrust family; this needs one of the ballistic planar family",
    );
    assert!(!dir.join("out2").exists(), "nothing written");
    fails_with(&traj(&["train-and-export", "--size", "5"]), "--size");
}

#[test]
fn low_thrust_generate_checks_its_model_and_request() {
    let dir = temp_dir("lt-generate");
    let w = low_thrust_weights(&dir);
    let out = dir.join("out");
    // A model of the family runs; an untrained one's guesses are results, not errors.
    let ok = traj(&[
        "--json",
        "low-thrust",
        "generate",
        "--weights",
        s(&w),
        "--depart",
        "2005-06-21",
        "--tof-days",
        "400",
        "--count",
        "2",
        "--refine",
        "--out",
        s(&out),
    ]);
    assert_eq!(ok.status.code(), Some(0), "{}", String::from_utf8_lossy(&ok.stderr));
    let v: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert_eq!(v["guesses"].as_array().unwrap().len(), 2);
    assert!(v["converged_fraction"].as_f64().is_some() && v["evaluations"].as_u64().unwrap() > 0);
    assert_eq!(v["request"]["m0_kg"], 1500.0);
    // A model that records no window takes any request.
    assert!(v["window"].is_null() && v["inside_window"].is_null());
    assert!(
        ["guesses.npy", "starts.csv", "summary.json"]
            .iter()
            .all(|f| out.join(f).is_file())
    );
    // `traj low-thrust generate --weights W --depart D --tof-days T EXTRA...`
    let generate = |weights: &str, depart: &str, tof: &str, extra: &[&str]| {
        let mut args = vec![
            "low-thrust",
            "generate",
            "--weights",
            weights,
            "--depart",
            depart,
            "--tof-days",
            tof,
        ];
        args.extend_from_slice(extra);
        traj(&args)
    };
    fails_with(
        &generate(traj_models::F32_TRAJW, "2005-06-21", "400", &[]),
        "the model is of the ballistic planar family; this needs a low-thrust model",
    );
    fails_with(
        &generate(s(&w), "2005-06-21", "600", &[]),
        "longer than the model's time scale",
    );
    fails_with(&generate(s(&w), "2005-13-01", "400", &[]), "--depart");
    fails_with(&generate(s(&w), "2005-06-21", "400", &["--count", "0"]), "--count");
    fails_with(&generate(s(&w), "2005-06-21", "400", &["--isp-s=-3"]), "--isp-s");
    fails_with(&generate(s(&w), "2005-06-21", "400", &["--steps", "0"]), "--steps 0");
    fails_with(
        &generate(s(&w), "2005-06-21", "400", &["--guidance=-1"]),
        "--guidance -1",
    );
    fails_with(
        &generate(s(&w), "2005-06-21", "400", &["--sampler", "langevin", "--steps", "8"]),
        "few-step options",
    );
}

//! Running child commands (output streamed, not captured) and timing named steps.

use std::process::{Command, ExitStatus};
use std::time::{Duration, Instant};

/// The cargo that runs xtask (`$CARGO`), else `cargo` from `PATH`.
pub fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// Prints `cmd` and runs it with inherited stdio; `Err` unless it exits 0.
pub fn run(cmd: &mut Command) -> Result<(), String> {
    let status = status(cmd)?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("`{}` failed ({status})", describe(cmd)))
    }
}

/// Prints `cmd`, runs it with inherited stdio and returns its exit status.
pub fn status(cmd: &mut Command) -> Result<ExitStatus, String> {
    eprintln!("xtask: $ {}", describe(cmd));
    cmd.status()
        .map_err(|e| format!("could not start `{}`: {e}", describe(cmd)))
}

/// Test counts summed over libtest's `test result: ...` lines.
///
/// A test that runs a child test binary and prints its output on failure nests a second
/// `running N tests` ... `test result:` block inside its own; only the outermost block of each
/// test binary is counted.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct TestCounts {
    /// Tests that passed.
    pub passed: u64,
    /// Tests that failed.
    pub failed: u64,
    /// Tests that were ignored (`#[ignore]`).
    pub ignored: u64,
    /// Tests that skipped themselves for a missing tool (a `SKIPPED ` line, written only where
    /// `TRAJ_ALLOW_SKIP` allows it); libtest counts them as passed.
    pub skipped_tools: u64,
    /// How many `running N tests` blocks are open.
    depth: u32,
}

impl TestCounts {
    /// Feeds one output line: opens a block on `running N tests`, and on libtest's
    /// `test result: ...` closes one and adds its counts if it was the outermost.
    pub fn add_line(&mut self, line: &str) {
        let line = line.trim();
        if line.starts_with("SKIPPED ") {
            self.skipped_tools += 1;
            return;
        }
        if line.starts_with("running ") && (line.ends_with(" test") || line.ends_with(" tests")) {
            self.depth += 1;
            return;
        }
        let Some(rest) = line.strip_prefix("test result: ") else {
            return;
        };
        self.depth = self.depth.saturating_sub(1);
        if self.depth > 0 {
            return;
        }
        let Some((_, counts)) = rest.split_once(". ") else {
            return;
        };
        for part in counts.split(';') {
            let mut words = part.split_whitespace();
            let (Some(n), Some(what)) = (words.next(), words.next()) else {
                continue;
            };
            let Ok(n) = n.parse::<u64>() else { continue };
            match what {
                "passed" => self.passed += n,
                "failed" => self.failed += n,
                "ignored" => self.ignored += n,
                _ => {}
            }
        }
    }

    /// The closing line, in the plain form CI reads: `tests: N passed, N failed, N skipped`,
    /// the tests that skipped themselves counted as skipped, not passed.
    pub fn line(&self) -> String {
        format!(
            "tests: {} passed, {} failed, {} skipped",
            self.passed.saturating_sub(self.skipped_tools),
            self.failed,
            self.ignored + self.skipped_tools
        )
    }
}

/// Like [`run`], but copies the child's stdout through line by line and adds libtest's
/// `test result:` lines to `counts` (stderr, where cargo's progress goes, is inherited).
pub fn run_counting_tests(cmd: &mut Command, counts: &mut TestCounts) -> Result<(), String> {
    use std::io::{BufRead, BufReader, Write};
    eprintln!("xtask: $ {}", describe(cmd));
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("could not start `{}`: {e}", describe(cmd)))?;
    let mut reader = BufReader::new(child.stdout.take().expect("stdout is piped"));
    let mut out = std::io::stdout();
    let mut line = Vec::new();
    loop {
        line.clear();
        match reader.read_until(b'\n', &mut line) {
            Ok(0) => break,
            Ok(_) => {
                let _ = out.write_all(&line);
                let _ = out.flush();
                counts.add_line(&String::from_utf8_lossy(&line));
            }
            Err(e) => {
                eprintln!("xtask: reading the output of `{}`: {e}", describe(cmd));
                break;
            }
        }
    }
    let status = child
        .wait()
        .map_err(|e| format!("waiting for `{}`: {e}", describe(cmd)))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("`{}` failed ({status})", describe(cmd)))
    }
}

/// Like [`run`], but kills `cmd` and everything it started (its process group) after
/// `limit`.
pub fn run_with_timeout(cmd: &mut Command, limit: Duration) -> Result<(), String> {
    use std::os::unix::process::CommandExt;
    eprintln!("xtask: $ {}   (time limit {} s)", describe(cmd), limit.as_secs());
    let mut child = cmd
        .process_group(0)
        .spawn()
        .map_err(|e| format!("could not start `{}`: {e}", describe(cmd)))?;
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return Ok(()),
            Ok(Some(status)) => return Err(format!("`{}` failed ({status})", describe(cmd))),
            Ok(None) if start.elapsed() > limit => {
                let group = format!("-{}", child.id());
                let _ = Command::new("kill").args(["-KILL", "--", &group]).status();
                let _ = child.wait();
                return Err(format!(
                    "`{}` did not finish within {} s and was killed",
                    describe(cmd),
                    limit.as_secs()
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => return Err(format!("waiting for `{}`: {e}", describe(cmd))),
        }
    }
}

/// Runs `cmd` quietly and returns its stdout when it exits 0.
pub fn output(cmd: &mut Command) -> Option<String> {
    let out = cmd.stderr(std::process::Stdio::null()).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `program arg1 arg2 ...` (with the working directory when it is set), for messages.
pub fn describe(cmd: &Command) -> String {
    let mut text = cmd.get_program().to_string_lossy().into_owned();
    for arg in cmd.get_args() {
        text.push(' ');
        text.push_str(&arg.to_string_lossy());
    }
    if let Some(dir) = cmd.get_current_dir() {
        text.push_str(&format!("   (in {})", dir.display()));
    }
    text
}

/// How a step ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// It ran and succeeded.
    Ok,
    /// It was not run, for the given reason.
    Skipped(String),
    /// It ran and failed, with the given message.
    Failed(String),
}

/// Named steps run one after another, with their outcomes and durations.
#[derive(Default)]
pub struct Steps {
    rows: Vec<(String, Duration, Outcome)>,
}

impl Steps {
    /// Runs `f` as the step `name`, announcing it and recording how it ended.
    pub fn run(&mut self, name: &str, f: impl FnOnce() -> Result<Outcome, String>) -> &Outcome {
        eprintln!("\nxtask: ==> {name}");
        let start = Instant::now();
        let outcome = f().unwrap_or_else(Outcome::Failed);
        let took = start.elapsed();
        match &outcome {
            Outcome::Ok => eprintln!("xtask: <== {name}: ok ({:.1} s)", took.as_secs_f64()),
            Outcome::Skipped(why) => eprintln!("xtask: <== {name}: skipped: {why}"),
            Outcome::Failed(why) => {
                eprintln!("xtask: <== {name}: FAILED ({:.1} s): {why}", took.as_secs_f64())
            }
        }
        self.rows.push((name.to_owned(), took, outcome));
        &self.rows.last().expect("just pushed").2
    }

    /// Whether any step failed.
    pub fn any_failed(&self) -> bool {
        self.rows.iter().any(|(_, _, o)| matches!(o, Outcome::Failed(_)))
    }

    /// A table of the steps, their outcomes and durations, with a total.
    pub fn summary(&self, title: &str) -> String {
        let width = self.rows.iter().map(|(n, _, _)| n.len()).max().unwrap_or(0);
        let mut text = format!("\n==== {title} ====\n");
        let mut total = Duration::ZERO;
        let (mut ok, mut skipped, mut failed) = (0, 0, 0);
        for (name, took, outcome) in &self.rows {
            total += *took;
            let word = match outcome {
                Outcome::Ok => {
                    ok += 1;
                    "ok".to_owned()
                }
                Outcome::Skipped(why) => {
                    skipped += 1;
                    format!("skipped ({why})")
                }
                Outcome::Failed(_) => {
                    failed += 1;
                    "FAILED".to_owned()
                }
            };
            text.push_str(&format!("  {name:<width$}  {:>7.1} s  {word}\n", took.as_secs_f64()));
        }
        // Deliberately not the "N passed, N failed" form: CI reads that as a test count.
        text.push_str(&format!(
            "  {:<width$}  {:>7.1} s  steps ok: {ok}, skipped: {skipped}, FAILED: {failed}\n",
            "total",
            total.as_secs_f64()
        ));
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_record_outcomes_and_failures() {
        let mut steps = Steps::default();
        steps.run("a", || Ok(Outcome::Ok));
        assert!(!steps.any_failed());
        steps.run("b", || Err("boom".to_owned()));
        steps.run("c", || Ok(Outcome::Skipped("why".to_owned())));
        assert!(steps.any_failed());
        let text = steps.summary("t");
        assert!(text.contains("FAILED"));
        assert!(text.contains("skipped (why)"));
        assert!(text.contains("steps ok: 1, skipped: 1, FAILED: 1"));
    }

    #[test]
    fn test_counts_add_up_outermost_libtest_result_lines() {
        let mut c = TestCounts::default();
        let output = "\
running 3 tests
test a ... ok
test b ... FAILED
failures:
---- b stdout ----
child failed:

running 1 test
test child ... FAILED
test result: FAILED. 0 passed; 1 failed; 0 ignored; 0 measured; 34 filtered out

test result: FAILED. 1 passed; 1 failed; 1 ignored; 0 measured; 0 filtered out; finished in 0.9s

running 24 tests
test result: ok. 24 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out; finished in 0.09s
";
        for line in output.lines() {
            c.add_line(line);
        }
        assert_eq!((c.passed, c.failed, c.ignored), (25, 1, 1));
        assert_eq!(c.line(), "tests: 25 passed, 1 failed, 1 skipped");
    }

    #[test]
    fn a_test_that_skipped_itself_counts_as_skipped_not_passed() {
        let mut c = TestCounts::default();
        for line in [
            "running 2 tests",
            "SKIPPED needs_qemu: qemu-system-arm is not on PATH",
            "test result: ok. 2 passed; 0 failed; 0 ignored; 0 measured; 0 filtered out",
        ] {
            c.add_line(line);
        }
        assert_eq!(c.line(), "tests: 1 passed, 0 failed, 1 skipped");
    }

    #[test]
    fn describe_shows_program_and_args() {
        let mut cmd = Command::new("echo");
        cmd.args(["a", "b"]);
        assert_eq!(describe(&cmd), "echo a b");
    }
}

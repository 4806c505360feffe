//! What a test does when a tool it needs (QEMU, Python with torch, onnxruntime, ...) is
//! missing.
//!
//! By default the test fails, naming the tool and the set-up step that installs it: a CI
//! machine with a broken set-up is red, never green by skipping. A developer without the tool
//! can opt out with `TRAJ_ALLOW_SKIP=1` (never set in CI): the test then writes a `SKIPPED`
//! line straight to stdout (past libtest's capture) and returns, and `cargo xtask test`
//! counts it as skipped, not passed.
//!
//! It also makes the tests' scratch folders ([`scratch_dir`]).

use std::io::Write;

/// The variable that allows skipping.
pub const ALLOW_SKIP: &str = "TRAJ_ALLOW_SKIP";

/// The prefix of the line a skipped test writes; `cargo xtask test` counts these lines.
pub const SKIPPED: &str = "SKIPPED ";

/// Whether skipping is allowed: `TRAJ_ALLOW_SKIP` is set to something other than `0` or empty.
pub fn skip_allowed() -> bool {
    std::env::var(ALLOW_SKIP).is_ok_and(|v| !v.is_empty() && v != "0")
}

/// Test `test` cannot run because `why` (which names the tool and how to install it). Panics
/// (the test fails) unless skipping is allowed; then writes `SKIPPED <test>: <why>` and
/// returns, and the caller returns too.
#[track_caller]
pub fn missing_tool(test: &str, why: &str) {
    if !skip_allowed() {
        panic!(
            "{test} cannot run: {why}. `cargo xtask setup` installs what the tests need; set {ALLOW_SKIP}=1 to skip such tests locally"
        );
    }
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{SKIPPED}{test}: {why}");
    let _ = out.flush();
}

/// A fresh, empty folder for a test's files, unique to this call (a random name under the
/// system temp dir that starts `traj-<tag>-`). It is kept after the test, for a look at what a
/// failing test wrote; a test that passes may remove it.
pub fn scratch_dir(tag: &str) -> std::path::PathBuf {
    tempfile::Builder::new()
        .prefix(&format!("traj-{tag}-"))
        .tempdir()
        .unwrap_or_else(|e| panic!("a scratch folder under {}: {e}", std::env::temp_dir().display()))
        .keep()
}

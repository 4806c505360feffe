//! Ctrl-C for the long commands.
//!
//! [`install`] sets a SIGINT handler (the `ctrlc` crate) for the whole process. The first
//! Ctrl-C only raises a flag: the long loops (sampling, generation, refinement, the dataset,
//! training) look at it between items and stop, commands look at it again before they write
//! their outputs, and the command line then ends with one `interrupted` line and exit status 2.
//! Every output is written atomically ([`crate::atomic`]), so nothing half-written is left, and
//! training writes its checkpoint before it stops (`traj train --resume` goes on from there).
//! A second Ctrl-C exits at once with status 130, the shell's convention for SIGINT.

use std::fmt;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);
static INSTALLED: OnceLock<bool> = OnceLock::new();

/// Installs the handler (once per process; later calls do nothing). Returns whether a handler
/// is in place (false if another one was installed first, as in some test harnesses).
pub fn install() -> bool {
    *INSTALLED.get_or_init(|| {
        ctrlc::set_handler(|| {
            if REQUESTED.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\ninterrupt: stopping at the next check (Ctrl-C again to quit at once)");
        })
        .is_ok()
    })
}

/// Whether Ctrl-C was pressed (or [`request`] called).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// Raises the flag as Ctrl-C does: for embedding programs and tests.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// `Err(Interrupted)` once Ctrl-C was pressed.
pub fn check() -> Result<(), Interrupted> {
    if requested() { Err(Interrupted) } else { Ok(()) }
}

/// A command stopped because of Ctrl-C.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Interrupted;

impl fmt::Display for Interrupted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("interrupted (Ctrl-C)")
    }
}

impl std::error::Error for Interrupted {}

//! Phase marks for counting instructions under QEMU.
//!
//! `tools/insn-count.c` (a TCG plugin) snapshots its instruction counter each time the first
//! instruction of [`traj_fw_mark`] executes (its address comes from the ELF's symbol table),
//! so the counts between marks are the cost of each phase. The firmware calls it in a fixed
//! order (see `run`: 0 before the score probe, 1 after it, per trajectory 2 before sampling,
//! 3 after it, 4 after the DRN, 6 before the refinement (uniform times and `corrector::refine`)
//! and 7 after it, and 5 at the end), which `tools/count-insns.sh` relies on.
//! The `low-thrust` build passes two: 0 before the solve and 1 after it (`src/run_low_thrust.rs`).
//! Without the plugin a mark costs a few instructions.

use core::sync::atomic::{AtomicU32, Ordering};

/// Marks passed so far. It is read at the end ([`passed`]) and logged: without a reader,
/// LTO deletes the stores and then the empty function, and the plugin has nothing to watch.
static PASSED: AtomicU32 = AtomicU32::new(0);

/// A phase boundary (`id` names it in the code; the plugin sees only the order).
// Exported unmangled (an unsafe attribute): sound because nothing else in the firmware
// defines a `traj_fw_mark` symbol.
#[unsafe(no_mangle)]
#[inline(never)]
pub extern "C" fn traj_fw_mark(id: u32) {
    let _ = core::hint::black_box(id);
    PASSED.fetch_add(1, Ordering::SeqCst);
}

/// The number of marks passed.
pub fn passed() -> u32 {
    PASSED.load(Ordering::SeqCst)
}

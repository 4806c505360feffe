//! Stack high-water mark: paint the free stack with a pattern at boot, find the deepest word
//! that no longer holds it at the end.
//!
//! cortex-m-rt puts the stack at the top of RAM (`_stack_start`) growing down towards the end
//! of the statics (`_stack_end`, after .data, .bss and .uninit). Everything between
//! `_stack_end` and the current stack pointer is unused at the start of `main`, so writing
//! the pattern there touches no live data. This is the firmware's only `unsafe` (raw,
//! volatile accesses to memory no Rust object owns); `traj-core` has none.

use core::ptr;
use core::sync::atomic::{AtomicUsize, Ordering};

/// The word painted into the free stack (an odd value no pointer or small integer has).
const PAINT: u32 = 0xC5AC_CE55;

/// Bytes below the painting function's own stack pointer left unpainted: the painting loop's
/// frame and anything the compiler spills live there.
const MARGIN: usize = 256;

/// The deepest high-water mark of the phases ended so far ([`end_phase`] repaints).
static DEEPEST: AtomicUsize = AtomicUsize::new(0);

// The declarations are sound: cortex-m-rt's `link.x` defines both symbols, and their type is
// never relied on, because only their addresses are taken (`&raw const`), never their values.
unsafe extern "C" {
    /// Top of the stack (exclusive), from cortex-m-rt's `link.x`.
    static _stack_start: u32;
    /// Lowest address the stack may reach: the end of the statics, from `link.x`.
    static _stack_end: u32;
}

fn stack_top() -> usize {
    (&raw const _stack_start) as usize
}

fn stack_limit() -> usize {
    (&raw const _stack_end) as usize
}

/// The stack region's size, bytes: RAM left after the statics.
pub fn region_bytes() -> usize {
    stack_top() - stack_limit()
}

/// Paints `[_stack_end, sp - MARGIN)` with [`PAINT`]. Call once, first thing in `main`.
#[inline(never)]
pub fn paint() {
    let sp = cortex_m::register::msp::read() as usize;
    let mut p = stack_limit();
    let end = sp.saturating_sub(MARGIN) & !3;
    while p < end {
        // SAFETY: `p` is word-aligned (both ends are) and lies between the end of the statics
        // and below this function's own frame: RAM that no Rust object owns at this point.
        unsafe { ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

/// Logs the high-water mark of the phase that just ended (`phase` names it) and repaints, so
/// that the next phase's mark is its own. The marks are depths below `_stack_start`, so each
/// includes the frames of the callers the phase ran in.
pub fn end_phase(phase: &str) {
    let depth = high_water_bytes();
    DEEPEST.fetch_max(depth, Ordering::Relaxed);
    defmt::info!("stack: phase {=str}: high-water {=usize} bytes", phase, depth);
    paint();
}

/// The high-water mark of the whole run so far: the deepest of the ended phases and the
/// current one.
pub fn run_high_water_bytes() -> usize {
    DEEPEST.load(Ordering::Relaxed).max(high_water_bytes())
}

/// The deepest the stack has reached since [`paint`], bytes below `_stack_start` (the
/// high-water mark; a lower bound if a frame happened to store the pattern itself).
#[inline(never)]
pub fn high_water_bytes() -> usize {
    let mut p = stack_limit();
    let top = stack_top();
    while p < top {
        // SAFETY: word-aligned reads of RAM inside the stack region; reading memory that the
        // stack may use is harmless (nothing is written).
        if unsafe { ptr::read_volatile(p as *const u32) } != PAINT {
            break;
        }
        p += 4;
    }
    top - p
}

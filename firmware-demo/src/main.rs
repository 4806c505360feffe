//! Firmware skeleton: traj-core on a Cortex-M4F, run under QEMU (mps2-an386).
//!
//! Prints one line through semihosting and exits 0 the same way, so
//! `cargo run --release` (the QEMU runner in `.cargo/config.toml`) reports success.
//! The real firmware (onboard sampling) comes with the firmware issue.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use traj_core::constants::DRN_POSITION_SCALE_KM;

#[entry]
fn main() -> ! {
    hprintln!(
        "firmware-demo: traj-core DRN position scale = {} km",
        DRN_POSITION_SCALE_KM
    );
    debug::exit(debug::EXIT_SUCCESS);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Reports the panic through semihosting and exits with a failure code.
#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    hprintln!("firmware-demo: panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

//! The single-board-computer backends of frsba: what a Raspberry Pi-class board uses instead
//! of the bridge board (docs/hardware.md) to switch the valves and read the pressures.
//!
//! - [`gpio`]: the two valves on two GPIO lines through the GPIO character device, switched
//!   by [`gpio::SoftPwm`], a thread of its own that executes the [`frsba_valve::CoilSchedule`]
//!   of each control window at its edge instants on `CLOCK_MONOTONIC`, with the bridge
//!   board's watchdog rule in the thread itself.
//! - [`sysfs_pwm`]: the two valves on two hardware PWM channels (`/sys/class/pwm`), which
//!   need no thread of ours but run their carrier free of the control windows.
//! - [`iio`]: the pressure sensors on an ADC through the IIO sysfs interface, calibrated to
//!   kPa and re-quantized onto the sensor data sheet's counts.
//!
//! Where they sit (ARCHITECTURE.md, "Where a new hardware backend goes"): a valve backend is
//! a sink in the valve-driver service behind the safety core, a pressure backend a source in
//! the sensor service. This crate is the device layer only: it depends on `frsba-valve` for
//! the schedule type, not on the pipeline or iceoryx2, so the services and tools that need a
//! backend link it without the transport, and its tests run on fake sysfs trees and fake
//! lines, without hardware or root. `README.md` beside this crate has the wiring and the
//! safety limits of each backend (what a SIGKILL leaves on the pins).

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod gpio;
pub mod iio;
pub mod sysfs_pwm;

#[cfg(test)]
mod testing;

pub use gpio::{
    FakeLines, GpioError, GpioLines, Lines, LinesError, Placement, Rejected, SoftPwm,
    SoftPwmConfig, SoftPwmCore, SoftPwmError, SoftPwmStats, Step,
};
pub use iio::{IioChannel, IioError, counts_for};
pub use sysfs_pwm::{SysfsPwm, SysfsPwmError};

/// `CLOCK_MONOTONIC` now, ns: the clock of the soft-PWM edges and of the episode start the
/// caller gives (the same clock as `std::time::Instant` on Linux, but as a number, so another
/// process or the sample headers can name an instant on it).
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    // CLOCK_MONOTONIC is never negative; u64 ns lasts 584 years of uptime.
    (t.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(t.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_ns_moves_forward_with_instant() {
        let a = monotonic_ns();
        let i = std::time::Instant::now();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let elapsed = i.elapsed().as_nanos() as u64;
        let b = monotonic_ns();
        assert!(b > a);
        // Same clock: [a, b] encloses what Instant measured inside it.
        assert!(b - a >= elapsed, "{} < {elapsed}", b - a);
    }
}

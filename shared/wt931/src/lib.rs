//! The WT931 inclinometer on a serial port: the edge between the device and the sensor service.
//!
//! The frame format itself (11 bytes from `0x55`, a byte sum) is parsed once, by
//! [`frsba_sensor::wt931::Parser`]; this crate adds what needs a port, a thread or a file:
//!
//! - [`source`]: a reader thread that keeps the latest angle reading with its arrival time, so
//!   the control loop never blocks on the UART and can tell a fresh reading from a stale one;
//! - [`setup`]: the device's configuration commands (return content, rate, baud, save) and
//!   their application with a measured check that the device then streams as asked;
//! - [`capture`]: a captured byte stream decoded to rows and the parser's counters, and a CSV
//!   of them, so a bench problem (noise, a wrong rate, a loose cable) can be looked at offline.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod capture;
pub mod setup;
pub mod source;

pub use capture::{Capture, CaptureError, CaptureStats, Decoder, Row};
pub use setup::{Baud, Content, Rate, SetupError, SetupReport, VerifyError};
pub use source::{ArrivalClock, Counters, Reading, SourceError, Stale, Wt931Source};

/// 8N1 at `baud` with `timeout` on every read and write: the WT931's only line format.
fn port_builder(
    port: &str,
    baud: u32,
    timeout: std::time::Duration,
) -> serialport::SerialPortBuilder {
    serialport::new(port, baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(timeout)
}

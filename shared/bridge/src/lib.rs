//! The valve-and-pressure bridge board of a real bench, in protocol v1 as `docs/hardware.md`
//! specifies it byte for byte: [`protocol`] frames, checks and parses every message (pure,
//! allocation-free, checked against `firmware/bridge/test/vectors.txt`, the vectors the C
//! firmware is tested against too); [`board`] is the board's rules as a pure core (watchdog,
//! over-pressure, `STOP`, the current and next window), the Rust mirror of the firmware and the
//! heart of the hardware-in-the-loop emulator that presents a simulated actuator as the board
//! on a pseudo-terminal; [`link`] is the host's side over a serial port or any byte stream, on
//! which the valve-driver service's bridge backend sends its schedules and reads the board's
//! pressure samples. The crate does I/O only in [`link`], so the protocol and the rules are
//! tested without hardware, and the board core and the host link are tested against each other
//! over a pseudo-terminal.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod board;
pub mod link;
pub mod protocol;

pub use board::{AppliedCoils, BoardConfig, BoardCore, BoardCounters, CoilChange, FirmwareInfo};
pub use link::{BridgeLink, DEFAULT_BAUD, LinkCounters, LinkError, NativePort};
pub use protocol::{
    BoardMessage, Edge, Edges, Faults, Frame, Hello, HelloAck, HostMessage, Receiver, RejectReason,
    Schedule, Status,
};

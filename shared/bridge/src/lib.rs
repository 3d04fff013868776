//! The valve-and-pressure bridge board (docs/hardware.md): protocol v1, the board's rules, the host's link.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod board;
pub mod protocol;

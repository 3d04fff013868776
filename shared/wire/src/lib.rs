//! The typed, fixed-size samples frsba's services exchange zero-copy over iceoryx2, their topic
//! names, and the small port helpers every service uses.
//!
//! Every message is `#[repr(C)]`, `Copy`, self-contained (no pointers, no heap) and starts with
//! a [`Header`]: the sequence number (the control-sample index k), the sample time in ns
//! (k · Ts), the episode it belongs to and the id of the process that wrote it. Sizes are
//! asserted at compile time so a layout change is a deliberate act.
//!
//! Transport is a type parameter (`iceoryx2::service::Service`): `ipc::Service` between processes,
//! `local::Service` inside one process (tests).

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod bus;
pub mod domain;
pub mod fault;
pub mod logging;
pub mod loss;
pub mod types;

pub use bus::{
    Bus, BusError, Delivery, Doorbell, Inbox, Outbox, Ringer, StopHandle, delivery, set_delivery,
};
pub use domain::{OwnedDomain, unique_domain};
pub use types::*;

/// Topic names (iceoryx2 service names). Each topic is a publish–subscribe service and an event
/// service of the same name; publishers notify the event after each sample.
pub mod topic {
    /// `plant-sim` (on hardware: `sensor`) → `sensor`, recorder: raw sensor readings of sample k.
    pub const RAW: &str = "frsba/plant/raw";
    /// `plant-sim` → recorder, orchestrator: the simulator's true state at sample k (sim only).
    pub const TRUTH: &str = "frsba/plant/truth";
    /// `sensor` → `controller`, `ident`, recorder: calibrated measurement of sample k.
    pub const MEASUREMENT: &str = "frsba/sensor/measurement";
    /// `controller` → `valve-driver`, recorder: duties and mode for window k, with diagnostics.
    pub const COMMAND: &str = "frsba/controller/command";
    /// `valve-driver` → `plant-sim`, recorder: the coil schedule actually applied in window k.
    pub const COILS: &str = "frsba/valve/coils";
    /// `valve-driver` → `sensor`, on a bridge-board rig only: the board's ADC counts of sample k
    /// (a `RawSample` whose angle is 0), from the board's STATUS of that tick; the board's
    /// clock is the chain's time master there. Not recorded: the sensor's complete `RawSample`
    /// of the same k, with the WT931's angle, is ([`RAW`]).
    pub const BOARD_RAW: &str = "frsba/board/raw";
    /// `frsba stop` → valve-driver: emergency stop (both valves closed until the driver
    /// restarts). Not recorded: the driver logs it, and the log is.
    pub const STOP: &str = "frsba/run/stop";
    /// orchestrator (`frsba run`, `ident`) → every service: what the next episode is.
    pub const EPISODE: &str = "frsba/run/episode";
    /// `ident` → recorder, viewer: the identification records with the model's output.
    pub const FIT: &str = "frsba/ident/fit";
    /// every process → recorder, viewer: warnings and errors the processes logged. Not a data
    /// topic: it is not in [`ALL`].
    pub const LOG: &str = "frsba/log";
    /// Every data topic, in chain order (what the recorder and the viewer subscribe to).
    pub const ALL: [&str; 7] = [EPISODE, RAW, TRUTH, MEASUREMENT, COMMAND, COILS, FIT];
}

/// `eprintln!` for the services: a line to stderr, or nothing when stderr is gone. A service's
/// stderr is a pipe its launcher reads; when the launcher died, `eprintln!` would panic the
/// service on its way out (its last "stopped" line), before it has finished its file.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stderr(), $($arg)*);
    }};
}

/// [`say!`] to stdout (`println!` that does not panic when stdout is gone).
#[macro_export]
macro_rules! say_stdout {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stdout(), $($arg)*);
    }};
}

/// The source text of the wire types, the topics and the bus, for the generator of their
/// Python mirrors (`tools/wire-mirrors`): the names, docs and constants the compiled types do
/// not carry. A change here rebuilds the generator.
#[doc(hidden)]
pub mod source_text {
    pub const TYPES: &str = include_str!("types.rs");
    pub const LIB: &str = include_str!("lib.rs");
    pub const BUS: &str = include_str!("bus.rs");
}

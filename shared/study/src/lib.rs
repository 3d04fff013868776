//! The in-process closed loop and the paper's whole study, built from the pure cores.
//!
//! - [`rig`]: plant + sensors + acquisition + PWM, one control period per call;
//! - [`closed_loop`]: a controller tracking a trajectory, the pressure loop tracking a
//!   multi-sine, with logs and indexes;
//! - [`identification`]: valve bench, Data 1/Data 2 excitation, SRIVC, the model file and the
//!   controller's model Ωγ;
//! - [`tuning`]: the relay experiment and the PID gains it gives;
//! - [`reach`]: which trajectories the actuator can reach, from a measured static map;
//! - [`study`]: everything over noise seeds, Tables I/III/IV and the paper's claims;
//! - [`sweep`]: the study on a family of actuators drawn around the configured plant;
//! - [`figures`], [`report`]: PNG figures and CSV/text output.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod bench_log;
pub mod claims;
pub mod closed_loop;
/// The configuration set, from the stages crate (every service loads the same).
pub mod config {
    pub use frsba_stages::config::*;
}
pub mod figures;
pub mod identification;
pub mod outputs;
pub mod placement;
pub mod progress;
pub mod reach;
pub mod report;
/// The simulated rig, from the stages crate.
pub mod rig {
    pub use frsba_stages::rig::*;
}
pub mod runner;
pub mod study;
pub mod sweep;
pub mod tuning;

pub use config::ConfigSet;

/// Why a study step failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Config(#[from] frsba_config::ConfigError),
    #[error(transparent)]
    Stage(#[from] frsba_stages::StageError),
    #[error("identification ({stage})")]
    Ident {
        stage: &'static str,
        #[source]
        source: frsba_ident::IdentError,
    },
    #[error("relay tuning: the relay stage holds no tuner")]
    RelayNoTuner,
    #[error("valve bench: the bench stage holds no run")]
    BenchNoRun,
    #[error("valve bench: the run's record ends at sample {last}, but {samples} were measured")]
    BenchShort { last: u64, samples: usize },
    #[error(
        "valve bench: the {} valve's run never reached its start pressure {start_kpa} kPa \
         within valve_bench.reach_timeout_s = {timeout_s} s",
        if *valve == 0 { "charging" } else { "exhaust" }
    )]
    BenchReach {
        valve: usize,
        start_kpa: f64,
        timeout_s: f64,
    },
    #[error(
        "valve bench: with timing.sample_hz = {sample_hz} and carrier_hz = {carrier_hz} no \
         control sample falls on a carrier edge again (the runs must start on edges)"
    )]
    BenchAlignment { sample_hz: f64, carrier_hz: f64 },
    #[error(
        "relay tuning: no sustained oscillation within relay.timeout_s = {timeout_s} s \
         ({cycles} cycles completed)"
    )]
    RelayTimeout { timeout_s: f64, cycles: u32 },
    #[error(
        "excitation placement: the static map gives {lo_kpa:.1}–{hi_kpa:.1} kPa for the \
         trajectories' angles widened to {:.1}–{:.1}° (study.toml excitation_placement.margin_deg \
         = {margin_deg}), narrower than {} kPa within [0, valve_safety.pressure_limit_kpa − \
         excitation_placement.headroom_kpa]; set mode = \"fixed\" with [data1.signal] and \
         [data2.signal] min/max to pin the range",
        angle_range_deg[0] - margin_deg,
        angle_range_deg[1] + margin_deg,
        crate::placement::MIN_WIDTH_KPA
    )]
    Placement {
        lo_kpa: f64,
        hi_kpa: f64,
        angle_range_deg: [f64; 2],
        margin_deg: f64,
    },
    #[error("{record} holds a non-finite sample")]
    NonFiniteSample { record: &'static str },
    #[error("the study ran no seed")]
    NoSeed,
    #[error("a study worker thread panicked")]
    WorkerPanicked,
    #[error("{}", path.display())]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot serialize to JSON", path.display())]
    Json {
        path: std::path::PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error(transparent)]
    Figure(#[from] figures::FigureError),
    /// An experiment on the pipeline failed: the IPC runner's `frsba_orchestrator`
    /// error (boxed: that crate depends on this one).
    #[error(transparent)]
    Pipeline(Box<dyn std::error::Error + Send + Sync>),
    /// A run rebuilt from a recording failed: `frsba_replay`'s error (boxed: that crate
    /// depends on this one).
    #[error(transparent)]
    Recording(Box<dyn std::error::Error + Send + Sync>),
}

/// The cores' errors a study step meets directly take the same path as through a stage
/// ([`frsba_stages::StageError`]), so each has one variant and one message.
macro_rules! through_stage {
    ($($core:ty),*) => {$(
        impl From<$core> for StudyError {
            fn from(e: $core) -> Self {
                Self::Stage(e.into())
            }
        }
    )*};
}
through_stage!(
    frsba_plant::PlantError,
    frsba_valve::PwmError,
    frsba_control::ControlError,
    frsba_signal::SignalError
);

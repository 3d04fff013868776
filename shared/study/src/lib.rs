//! The in-process closed loop and the paper's whole study, built from the pure cores.
//!
//! - [`rig`]: plant + sensors + acquisition + PWM, one control period per call;
//! - [`closed_loop`]: a controller tracking a trajectory, the pressure loop tracking a
//!   multi-sine, with logs and indexes;
//! - [`identification`]: valve bench, Data 1/Data 2 excitation, SRIVC, the model file and the
//!   controller's model Ωγ;
//! - [`tuning`]: the relay experiment and the PID gains it gives;
//! - [`study`]: everything over noise seeds, Tables I/III/IV and the paper's claims;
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
pub mod progress;
pub mod report;
/// The simulated rig, from the stages crate.
pub mod rig {
    pub use frsba_stages::rig::*;
}
pub mod runner;
pub mod study;
pub mod tuning;

pub use config::ConfigSet;

/// Why a study step failed.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Config(#[from] frsba_config::ConfigError),
    #[error(transparent)]
    Stage(#[from] frsba_stages::StageError),
    #[error("plant: {0}")]
    Plant(#[from] frsba_plant::PlantError),
    #[error("sensor: {0}")]
    Sensor(#[from] frsba_sensor::SensorError),
    #[error("PWM: {0}")]
    Pwm(#[from] frsba_valve::PwmError),
    #[error("controller: {0}")]
    Control(#[from] frsba_control::ControlError),
    #[error("signal: {0}")]
    Signal(#[from] frsba_signal::SignalError),
    #[error("identification ({stage}): {source}")]
    Ident {
        stage: &'static str,
        #[source]
        source: frsba_ident::IdentError,
    },
    #[error("relay tuning: {0}")]
    Relay(String),
    #[error("{}: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Figure(#[from] figures::FigureError),
    #[error("{0}")]
    Other(String),
}

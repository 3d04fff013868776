//! The simulated actuator and its valves and sensors: the default hardware.
//!
//! The project runs on this simulator unless real hardware is configured, so it must face
//! identification and control with what the paper's bench faced (SPEC §3): a truth that is
//! *not* the paper's second-order model (stiffening, Dahl hysteresis, a Maxwell branch, a
//! growing volume — each with a switch), real PWM with electromechanical valve delays instead
//! of the averaged valve law, and quantized, noisy, late sensors.
//!
//! Per control sample the caller does
//! ```text
//! schedule = pwm.window(k, duty)        // frsba-valve: coil edges of [t_k, t_k+1)
//! truth    = plant.advance(&schedule)   // integrate the window, events and all
//! raw      = sensors.sample(&truth)     // what the devices report at t_k+1
//! ```
//! [`ValveRig`] is the valve bench used to identify the valve compensation (Eq. 8).

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod board;
pub mod config;
pub mod family;
pub mod model;
pub mod plant;
pub mod rig;
pub mod sensors;
pub mod valve;

pub use board::{BoardWindow, SimulatedBoard};
pub use config::{
    ActuatorConfig, ChamberConfig, HysteresisConfig, InclinometerConfig, IntegratorConfig,
    MAX_LATENCY_SAMPLES, NoiseConfig, PlantConfig, PressureSensorConfig, SensorConfig,
    StiffeningConfig, SupplyConfig, ValvesConfig, ViscoelasticConfig, VolumeGrowthConfig,
};
pub use family::{DrawnPlant, FamilyRange, RangePosition, draw_family, draw_plant};
pub use model::TruthModel;
pub use plant::{Plant, TruthState};
pub use rig::{RigFlow, ValveRig};
pub use sensors::{RawReadings, SensorModel};
pub use valve::ValveDelay;

/// Why a plant component cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A configuration value is out of its domain; names the dotted field and the value.
    #[error(transparent)]
    Invalid(#[from] frsba_config::Invalid),
    /// The sensors' data sheet the simulated sensors follow is out of its domain (field
    /// relative to `sensors.toml`).
    #[error("sensor data sheet (sensors.toml): {0}")]
    SensorSheet(frsba_config::Invalid),
    #[error("valve index {0}: must be 0 (charging) or 1 (exhaust)")]
    ValveIndex(usize),
    #[error("valve {valve} passes no air at chamber_kpa = {chamber_kpa}")]
    NoFlow { valve: usize, chamber_kpa: f64 },
}

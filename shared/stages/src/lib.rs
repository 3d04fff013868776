//! The stages of one control period, each a pure step over typed inputs and outputs, and the
//! configuration set they run from.
//!
//! A period, in the order the in-process rig ([`rig::SimulatedRig`]) and the lockstep pipeline
//! both follow:
//!
//! 1. [`PlantStage::sample`]: the sensors read the plant at t_k (raw readings);
//! 2. [`SensorStage::step`]: acquisition turns them into a measurement (angle, rate, pressures);
//! 3. [`ControllerStage::step`]: the controller decides duties and mode from the measurement;
//! 4. [`DriverStage::window`]: the valve driver's safety core checks the command against the
//!    chamber reading and the PWM cuts window k's coil schedule;
//! 5. [`PlantStage::advance`]: the plant integrates the schedule to t_k+1.
//!
//! In process, [`rig::SimulatedRig`] calls 1, 2, 4, 5 and the study's loops call 3 between;
//! over iceoryx2 each service (plant-sim: 1 and 5, sensor: 2, controller: 3, valve-driver: 4)
//! is the same stage behind a bus adapter. No stage reads the bus, the clock or the
//! simulator's state beyond what its inputs carry.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod config;
pub mod controller;
pub mod driver;
pub mod io;
pub mod kind;
pub mod plant;
pub mod rig;
pub mod sensor;

pub use config::ConfigSet;
pub use controller::{ControllerStage, StaircaseLevels, build_controller};
pub use driver::{DriverStage, Window};
pub use kind::ControllerKind;
pub use plant::{PlantStage, plant_with_seed};
pub use sensor::SensorStage;

/// What a stage cannot be built from.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error("plant")]
    Plant(#[from] frsba_plant::PlantError),
    #[error("sensor")]
    Sensor(#[from] frsba_sensor::SensorError),
    #[error("PWM")]
    Pwm(#[from] frsba_valve::PwmError),
    #[error("controller")]
    Control(#[from] frsba_control::ControlError),
    #[error("signal")]
    Signal(#[from] frsba_signal::SignalError),
    #[error("unknown trajectory `{0}`")]
    UnknownTrajectory(String),
    #[error("unknown excitation record {0} (1: Data 1, 2: Data 2)")]
    UnknownRecord(u8),
    #[error("staircase {field} = {value}: {reason}")]
    Staircase {
        field: &'static str,
        value: String,
        reason: &'static str,
    },
}

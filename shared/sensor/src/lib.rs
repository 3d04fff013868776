//! Sensor acquisition core: calibration of raw readings, angular-rate estimation, WT931 frame
//! parsing.
//!
//! Both the simulated plant and the real hardware deliver [`RawReadings`]: what the devices
//! put on the wire (inclinometer counts, ADC counts of the two pressure sensors). Everything
//! downstream works on the calibrated [`Measurement`] produced here, so the controller cannot
//! tell (and must not care) whether it runs on the simulator or the bench. The quantization
//! laws live in this crate once ([`angle_counts_from_deg`], [`PressureScale`]): the simulator
//! quantizes with them and the calibration inverts them, so the two cannot drift apart.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod acquisition;
pub mod calibration;
pub mod datasheet;
pub mod rate;
pub mod readings;
pub mod wt931;

pub use acquisition::{Acquisition, AcquisitionConfig, Measurement};
pub use calibration::{AngleCalibration, Calibration, CalibrationConfig};
pub use datasheet::{InclinometerSheet, MAX_LATENCY_SAMPLES, PressureSensorSheet, SensorSheet};
pub use rate::{AngleRateEstimator, RateEstimatorConfig};
pub use readings::{
    ANGLE_DEG_PER_COUNT, PressureScale, RawReadings, angle_counts_from_deg, deg_from_angle_counts,
};

/// Why a sensor-side component cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    /// A parameter is out of its domain; the message names the field and the value.
    #[error(transparent)]
    Invalid(#[from] frsba_config::Invalid),
}

//! The per-sample acquisition step: raw readings → calibrated measurement with rate.

use frsba_config::{Invalid, Validate, positive};
use serde::{Deserialize, Serialize};

use crate::SensorError;
use crate::calibration::{Calibration, CalibrationConfig};
use crate::rate::{AngleRateEstimator, RateEstimatorConfig};
use crate::readings::RawReadings;

/// What the controller sees of one sample (an IPC message: fixed size, `Copy`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Measurement {
    /// Sample instant, s.
    pub time_s: f64,
    /// Bending angle, deg.
    pub angle_deg: f64,
    /// Estimated bending rate, deg/s.
    pub rate_dps: f64,
    /// Chamber pressure, kPa gauge.
    pub chamber_kpa: f64,
    /// Supply pressure, kPa gauge.
    pub supply_kpa: f64,
}

/// Configuration of the acquisition core (tables `[calibration.*]` and `[rate]`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcquisitionConfig {
    pub calibration: CalibrationConfig,
    #[serde(default)]
    pub rate: RateEstimatorConfig,
}

impl Validate for AcquisitionConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.calibration
            .validate()
            .map_err(|e| e.within("calibration"))?;
        self.rate.validate().map_err(|e| e.within("rate"))
    }
}

/// Calibration followed by rate estimation, once per control sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Acquisition {
    calibration: Calibration,
    rate: AngleRateEstimator,
}

impl Acquisition {
    /// Build from a config, for samples at `sample_hz`.
    pub fn new(config: &AcquisitionConfig, sample_hz: f64) -> Result<Self, SensorError> {
        config.validate()?;
        positive("sample_hz", sample_hz)?;
        Ok(Self::from_parts(
            Calibration::new(&config.calibration)?,
            AngleRateEstimator::from_config(&config.rate, sample_hz)?,
        ))
    }

    /// Build from ready components.
    pub fn from_parts(calibration: Calibration, rate: AngleRateEstimator) -> Self {
        Self { calibration, rate }
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Forget the rate history (e.g. after a gap in the samples).
    pub fn reset(&mut self) {
        self.rate.reset();
    }

    /// Process one sample.
    #[inline]
    pub fn step(&mut self, raw: &RawReadings) -> Measurement {
        let (angle_deg, chamber_kpa, supply_kpa) = self.calibration.calibrate(raw);
        Measurement {
            time_s: raw.time_s,
            angle_deg,
            rate_dps: self.rate.step(angle_deg),
            chamber_kpa,
            supply_kpa,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::readings::{PressureScale, angle_counts_from_deg};

    #[test]
    fn combines_calibration_and_rate() {
        let config = AcquisitionConfig::default();
        let mut acq = Acquisition::new(&config, 200.0).unwrap();
        let scale = PressureScale::default();
        let mut last = Measurement::default();
        // 8192 counts = 45°; +2 counts per sample = 2·0.0054932·200 = 2.197 deg/s.
        for k in 0..300i16 {
            let raw = RawReadings {
                time_s: f64::from(k) / 200.0,
                angle_counts: 8192 + 2 * k,
                chamber_pressure_counts: scale.counts_from_kpa(50.0),
                supply_pressure_counts: scale.counts_from_kpa(250.0),
            };
            last = acq.step(&raw);
        }
        assert_eq!(last.time_s, 299.0 / 200.0);
        assert_eq!(angle_counts_from_deg(last.angle_deg), 8192 + 598);
        assert!((last.rate_dps - 2.0 * 180.0 / 32768.0 * 200.0).abs() < 1e-9);
        assert!((last.chamber_kpa - 50.0).abs() <= 0.5 * scale.kpa_per_count());
        assert!((last.supply_kpa - 250.0).abs() <= 0.5 * scale.kpa_per_count());
    }

    #[test]
    fn invalid_rate_config_names_the_dotted_field() {
        let mut config = AcquisitionConfig::default();
        config.rate.cutoff_hz = -30.0;
        let SensorError::Invalid(e) = Acquisition::new(&config, 200.0).unwrap_err();
        assert_eq!(e.field, "rate.cutoff_hz");
        assert_eq!(e.value, "-30");
    }
}

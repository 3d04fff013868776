//! The sensor stage: acquisition of the raw readings (calibration, rate estimate).

use frsba_plant::RawReadings;
use frsba_sensor::{Acquisition, AcquisitionConfig, Measurement, RateEstimatorConfig, SensorSheet};

use crate::StageError;

/// Raw readings → measurements, one sample at a time.
#[derive(Debug)]
pub struct SensorStage {
    acquisition: Acquisition,
}

impl SensorStage {
    /// Acquisition with the calibration of the sensors' data sheet `sheet` and the rate
    /// estimator `rate`.
    pub fn new(
        sheet: &SensorSheet,
        rate: &RateEstimatorConfig,
        sample_hz: f64,
    ) -> Result<Self, StageError> {
        let config = AcquisitionConfig {
            calibration: sheet.calibration(),
            rate: *rate,
        };
        Ok(Self {
            acquisition: Acquisition::new(&config, sample_hz)?,
        })
    }

    /// Step 2 of a period.
    pub fn step(&mut self, raw: &RawReadings) -> Measurement {
        self.acquisition.step(raw)
    }
}

//! The simulated test rig: plant, sensors, acquisition and PWM joined in one process, one
//! control period at a time. This is what the multi-process pipeline splits into `plant-sim`,
//! `sensor` and `valve-driver`; the order of operations here (sample the sensors at t_k, run
//! acquisition, let the controller decide, turn the duty into the coil schedule of window k,
//! integrate the plant to t_k+1) is the order the pipeline's lockstep chain follows.

use frsba_plant::{Plant, PlantConfig, SensorModel, TruthState};
use frsba_sensor::{Acquisition, AcquisitionConfig, Measurement, RateEstimatorConfig};
use frsba_valve::{Command, PwmGenerator, SafetyConfig, SafetyStats, ValveSafety};

use crate::StudyError;
use crate::config::TimingConfig;

/// Plant + sensors + acquisition + PWM, advanced one control period per call.
#[derive(Debug)]
pub struct SimulatedRig {
    plant: Plant,
    sensors: SensorModel,
    acquisition: Acquisition,
    pwm: PwmGenerator,
    safety: ValveSafety,
    /// Chamber pressure of the last measurement: the valve driver's over-pressure check.
    chamber_kpa: f64,
    sample_hz: f64,
    k: u64,
    truth: TruthState,
}

impl SimulatedRig {
    pub fn new(
        config: &PlantConfig,
        timing: &TimingConfig,
        rate: &RateEstimatorConfig,
        safety: &SafetyConfig,
    ) -> Result<Self, StudyError> {
        let plant = Plant::new(config)?;
        let truth = *plant.state();
        let acquisition = AcquisitionConfig {
            calibration: config.sensors.calibration(),
            rate: *rate,
        };
        Ok(Self {
            sensors: SensorModel::new(&config.sensors, &config.noise)?,
            acquisition: Acquisition::new(&acquisition, timing.sample_hz)?,
            pwm: PwmGenerator::new(timing.carrier_hz, timing.sample_hz)?,
            safety: ValveSafety::new(safety.clone()),
            chamber_kpa: f64::NAN,
            sample_hz: timing.sample_hz,
            k: 0,
            truth,
            plant,
        })
    }

    /// Index of the current control sample.
    pub fn sample_index(&self) -> u64 {
        self.k
    }

    /// Time of the current control sample, s.
    pub fn time_s(&self) -> f64 {
        self.k as f64 / self.sample_hz
    }

    /// The true plant state at the current sample (for logs and figures, never for control).
    pub fn truth(&self) -> &TruthState {
        &self.truth
    }

    /// Sample the sensors at the current instant and run acquisition. Call once per period,
    /// before [`SimulatedRig::apply`].
    pub fn measure(&mut self) -> Measurement {
        let raw = self.sensors.sample(&self.truth);
        let m = self.acquisition.step(&raw);
        self.chamber_kpa = m.chamber_kpa;
        m
    }

    /// Apply the controller's duties and mode for the current period through the valve
    /// driver's safety core and PWM (exactly what the `valve-driver` service does), then
    /// advance the plant to the next sample.
    pub fn apply(&mut self, duty: [f64; 2], mode: u8) {
        let now_s = self.time_s();
        let command = Command {
            source_id: 1,
            seq: self.k,
            sample_time_s: now_s,
            duty,
            mode,
        };
        let safe = self.safety.step(now_s, Some(&command), self.chamber_kpa);
        let schedule = self.pwm.window_cut(self.k, safe.duty, safe.cut);
        self.truth = self.plant.advance(&schedule);
        self.k += 1;
    }

    /// What the valve driver's safety core did so far (rejections, watchdog trips).
    pub fn safety_stats(&self) -> &SafetyStats {
        self.safety.stats()
    }
}

//! The simulated test rig: the plant, sensor and valve-driver stages composed in one process,
//! one control period at a time. The controller stage runs between [`SimulatedRig::measure`]
//! and [`SimulatedRig::apply`] (the study's loops); the multi-process pipeline puts each stage
//! in its own service and follows the same order (the crate's documentation lists it).

use frsba_plant::{PlantConfig, TruthState};
use frsba_sensor::{Measurement, RateEstimatorConfig, SensorSheet};
use frsba_valve::{Command, SafetyConfig, SafetyStats};

use frsba_control::{ControlOutput, Reference};

use crate::config::{ConfigSet, TimingConfig};
use crate::{ControllerStage, DriverStage, PlantStage, SensorStage, StageError};

/// What one control period saw and decided.
#[derive(Debug, Clone, Copy)]
pub struct Period {
    /// The sample index k.
    pub k: u64,
    /// The plant's true state at t_k (for logs and figures, never for control).
    pub truth: TruthState,
    pub measurement: Measurement,
    pub output: ControlOutput,
    pub reference: Reference,
}

/// Plant + sensors + acquisition + valve driver, advanced one control period per call.
#[derive(Debug)]
pub struct SimulatedRig {
    plant: PlantStage,
    sensor: SensorStage,
    driver: DriverStage,
    /// Chamber pressure of the last measurement: the valve driver's over-pressure check.
    chamber_kpa: f64,
    sample_hz: f64,
    k: u64,
}

impl SimulatedRig {
    /// The simulated `plant` with the sensors of the data sheet `sheet`, acquisition with
    /// `rate`, and the valve driver at `timing` with `safety`.
    pub fn new(
        plant: &PlantConfig,
        sheet: &SensorSheet,
        timing: &TimingConfig,
        rate: &RateEstimatorConfig,
        safety: &SafetyConfig,
    ) -> Result<Self, StageError> {
        Ok(Self {
            plant: PlantStage::new(plant, sheet)?,
            sensor: SensorStage::new(sheet, rate, timing.sample_hz)?,
            driver: DriverStage::new(timing, safety)?,
            chamber_kpa: f64::NAN,
            sample_hz: timing.sample_hz,
            k: 0,
        })
    }

    /// The rig of `plant` (the hardware) with everything else from `configs`: the sensors'
    /// data sheet, the timing, acquisition and the valve driver's safety limits.
    pub fn of(plant: &PlantConfig, configs: &ConfigSet) -> Result<Self, StageError> {
        let study = &configs.study;
        Self::new(
            plant,
            &configs.sensors,
            &study.timing,
            &study.acquisition,
            &study.valve_safety,
        )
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
        self.plant.truth()
    }

    /// One whole control period, in the order every transport follows: sensors and acquisition
    /// ([`SimulatedRig::measure`]), the `controller` stage, then the valve driver and the plant
    /// ([`SimulatedRig::apply`]).
    pub fn period(&mut self, controller: &mut ControllerStage) -> Period {
        let k = self.k;
        let truth = *self.truth();
        let measurement = self.measure();
        let (output, reference) = controller.step(k, &measurement);
        self.apply(output.duty, output.mode.as_u8());
        Period {
            k,
            truth,
            measurement,
            output,
            reference,
        }
    }

    /// Steps 1 and 2 of the period: sample the sensors at the current instant and run
    /// acquisition. Call once per period, before [`SimulatedRig::apply`].
    pub fn measure(&mut self) -> Measurement {
        let raw = self.plant.sample();
        let m = self.sensor.step(&raw);
        self.chamber_kpa = m.chamber_kpa;
        m
    }

    /// Steps 4 and 5: the controller's duties and mode for the current period through the
    /// valve-driver stage (what the `valve-driver` service runs), then the plant to the next
    /// sample.
    pub fn apply(&mut self, duty: [f64; 2], mode: u8) {
        let now_s = self.time_s();
        let command = Command {
            source_id: 1,
            seq: self.k,
            sample_time_s: now_s,
            duty,
            mode,
        };
        let window = self
            .driver
            .window(self.k, now_s, Some(&command), self.chamber_kpa);
        self.plant.advance(&window.schedule);
        self.k += 1;
    }

    /// What the valve driver's safety core did so far (rejections, watchdog trips).
    pub fn safety_stats(&self) -> &SafetyStats {
        self.driver.stats()
    }
}

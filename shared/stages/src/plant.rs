//! The plant stage: the actuator and its sensors (the simulator; on hardware, the devices).

use frsba_plant::{Plant, PlantConfig, RawReadings, SensorModel, TruthState};
use frsba_sensor::SensorSheet;
use frsba_valve::CoilSchedule;

use crate::StageError;

/// `plant` with the sensor-noise seed `seed` (every other value as configured).
pub fn plant_with_seed(plant: &PlantConfig, seed: u64) -> PlantConfig {
    let mut p = plant.clone();
    p.noise.seed = seed;
    p
}

/// The simulated actuator and its sensors, at one sample at a time.
#[derive(Debug)]
pub struct PlantStage {
    plant: Plant,
    sensors: SensorModel,
}

impl PlantStage {
    /// The plant of `config` at rest, with the sensors of the data sheet `sheet` (their noise
    /// from `config`, seeded by `config.noise.seed`).
    pub fn new(config: &PlantConfig, sheet: &SensorSheet) -> Result<Self, StageError> {
        Ok(Self {
            plant: Plant::new(config)?,
            sensors: SensorModel::new(&config.sensors, sheet, &config.noise)?,
        })
    }

    /// The true state at the current sample (for logs, figures and the truth topic; never for
    /// identification or control).
    pub fn truth(&self) -> &TruthState {
        self.plant.state()
    }

    /// Step 1 of a period: what the sensors read at the current sample.
    pub fn sample(&mut self) -> RawReadings {
        self.sensors.sample(self.plant.state())
    }

    /// Step 5 of a period: integrate the window's coil schedule to the next sample.
    pub fn advance(&mut self, schedule: &CoilSchedule) -> TruthState {
        self.plant.advance(schedule)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> PlantConfig {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/plant.toml");
        frsba_config::load(std::path::Path::new(path)).unwrap()
    }

    #[test]
    fn the_same_seed_reads_the_same_and_another_seed_does_not() {
        let closed = CoilSchedule::constant(0.0, 0.005, [false; 2]);
        let run = |seed| {
            let mut p = PlantStage::new(&plant_with_seed(&config(), seed), &SensorSheet::default())
                .unwrap();
            (0..50)
                .map(|_| {
                    let r = p.sample();
                    p.advance(&closed);
                    r.angle_counts
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }
}

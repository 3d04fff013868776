//! What passes between the sensor stage and the controller stage.

use frsba_control::{ControlInput, Reference};
use frsba_sensor::Measurement;
use frsba_signal::TrajectorySample;

/// Number of control samples in `duration_s` at `sample_hz`.
pub fn sample_count(duration_s: f64, sample_hz: f64) -> usize {
    (duration_s * sample_hz).round() as usize
}

/// The reference a controller sees, from a trajectory sample.
pub fn reference_from(sample: &TrajectorySample) -> Reference {
    Reference {
        angle_deg: sample.angle_deg,
        rate_dps: sample.rate_dps,
        accel_dps2: sample.accel_dps2,
        jerk_dps3: sample.jerk_dps3,
    }
}

/// The controller's input from a measurement and a reference.
pub fn control_input(m: &Measurement, reference: Reference) -> ControlInput {
    ControlInput {
        time_s: m.time_s,
        angle_deg: m.angle_deg,
        rate_dps: m.rate_dps,
        pressure_kpa: m.chamber_kpa,
        supply_kpa: m.supply_kpa,
        reference,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_round_to_the_nearest_sample() {
        assert_eq!(sample_count(15.0, 200.0), 3000);
        assert_eq!(sample_count(0.0049, 200.0), 1);
        assert_eq!(sample_count(0.0024, 200.0), 0);
    }
}

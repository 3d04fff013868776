//! The sensors' data sheet (`config/sensors.toml`): what a lab knows of its sensors from their
//! documentation and mounting — the inclinometer's resolution, latency and mounting, each
//! pressure sensor's ADC and range — and nothing it would have to measure on the actuator.
//!
//! Two sides read it. Acquisition turns counts into degrees and kPa with it
//! ([`SensorSheet::calibration`]), and identification aligns the angle with the pressure by the
//! sheet's latencies ([`SensorSheet::angle_lag_samples`]). The simulator builds its sensors
//! from the same sheet (quantization, latency, mounting; the noise levels are the simulated
//! hardware's own, in `plant.toml`), so the simulated devices are the ones the sheet describes.
//! A lab with other sensors fills in this file; nothing else changes.

use frsba_config::{Invalid, Validate, in_range};
use serde::{Deserialize, Serialize};

use crate::calibration::{AngleCalibration, CalibrationConfig};
use crate::readings::{ANGLE_DEG_PER_COUNT, PressureScale};

/// Longest sensor latency a data sheet may give, control samples (the simulator's delay lines
/// are this long).
pub const MAX_LATENCY_SAMPLES: u32 = 16;

/// The bending range every inclinometer must cover without saturating its counts, deg.
pub const BENDING_RANGE_DEG: f64 = 90.0;

/// `config/sensors.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSheet {
    pub inclinometer: InclinometerSheet,
    pub chamber_pressure: PressureSensorSheet,
    pub supply_pressure: PressureSensorSheet,
}

/// The inclinometer (Wit-Motion WT931 on the paper's bench).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InclinometerSheet {
    /// One count of the angle output, deg (WT931: 180/32768, the device's fixed scale).
    pub resolution_deg: f64,
    /// Delivery delay of a reading, control samples (0..=16).
    pub latency_samples: u32,
    /// +1 if the raw axis increases with bending, −1 if it decreases.
    pub sign: i32,
    /// Raw reading at the straight pose, deg.
    pub zero_deg: f64,
}

/// A pressure sensor read through an ADC (FESTO SPAN-like on the paper's bench).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureSensorSheet {
    /// ADC resolution, bits (2..=16).
    pub bits: u32,
    /// Pressure at count 0 and at full scale, kPa gauge.
    pub range_kpa: [f64; 2],
    /// Delivery delay of a reading, control samples (0..=16).
    pub latency_samples: u32,
}

impl Default for InclinometerSheet {
    /// A WT931 mounted with its axis along the bending, one sample late.
    fn default() -> Self {
        Self {
            resolution_deg: ANGLE_DEG_PER_COUNT,
            latency_samples: 1,
            sign: 1,
            zero_deg: 0.0,
        }
    }
}

impl Default for PressureSensorSheet {
    /// 14 bits over −100..1000 kPa, no latency.
    fn default() -> Self {
        let scale = PressureScale::default();
        Self {
            bits: scale.bits,
            range_kpa: scale.range_kpa,
            latency_samples: 0,
        }
    }
}

impl InclinometerSheet {
    /// The mounting and scale acquisition inverts.
    pub fn calibration(&self) -> AngleCalibration {
        AngleCalibration {
            sign: self.sign,
            zero_deg: self.zero_deg,
            resolution_deg: self.resolution_deg,
        }
    }
}

impl PressureSensorSheet {
    /// The ADC scale of this sensor.
    pub fn scale(&self) -> PressureScale {
        PressureScale {
            bits: self.bits,
            range_kpa: self.range_kpa,
        }
    }

    /// One ADC count, kPa (the reading's quantization step).
    pub fn kpa_per_count(&self) -> f64 {
        self.scale().kpa_per_count()
    }
}

impl SensorSheet {
    /// The calibration acquisition applies to the raw readings.
    pub fn calibration(&self) -> CalibrationConfig {
        CalibrationConfig {
            angle: self.inclinometer.calibration(),
            chamber_pressure: self.chamber_pressure.scale(),
            supply_pressure: self.supply_pressure.scale(),
        }
    }

    /// Samples the angle reading arrives after the chamber-pressure reading of the same
    /// instant (0 when the pressure is the later one): what identification shifts the angle
    /// record by.
    pub fn angle_lag_samples(&self) -> usize {
        self.inclinometer
            .latency_samples
            .saturating_sub(self.chamber_pressure.latency_samples) as usize
    }
}

fn latency(samples: u32) -> Result<(), Invalid> {
    if samples > MAX_LATENCY_SAMPLES {
        return Err(Invalid::new(
            "latency_samples",
            samples,
            format!("must be at most {MAX_LATENCY_SAMPLES} control samples"),
        ));
    }
    Ok(())
}

impl Validate for InclinometerSheet {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("resolution_deg", self.resolution_deg, 1e-6, 1.0)?;
        let span_deg = f64::from(i16::MAX) * self.resolution_deg;
        if span_deg < BENDING_RANGE_DEG {
            return Err(Invalid::new(
                "resolution_deg",
                self.resolution_deg,
                format!(
                    "the signed 16-bit counts would saturate at ±{span_deg:.3}°, inside the \
                     {BENDING_RANGE_DEG}° bending range"
                ),
            ));
        }
        latency(self.latency_samples)?;
        self.calibration().validate()
    }
}

impl Validate for PressureSensorSheet {
    fn validate(&self) -> Result<(), Invalid> {
        self.scale().validate()?;
        latency(self.latency_samples)
    }
}

impl Validate for SensorSheet {
    fn validate(&self) -> Result<(), Invalid> {
        self.inclinometer
            .validate()
            .map_err(|e| e.within("inclinometer"))?;
        self.chamber_pressure
            .validate()
            .map_err(|e| e.within("chamber_pressure"))?;
        self.supply_pressure
            .validate()
            .map_err(|e| e.within("supply_pressure"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn shipped() -> SensorSheet {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sensors.toml");
        frsba_config::load(&path).unwrap()
    }

    #[test]
    fn the_shipped_sheet_is_the_default_a_wt931_and_two_14_bit_sensors() {
        let s = shipped();
        assert_eq!(s, SensorSheet::default());
        assert_eq!(s.inclinometer.resolution_deg, 180.0 / 32768.0);
        assert_eq!(s.angle_lag_samples(), 1);
        let cal = s.calibration();
        assert_eq!(cal.chamber_pressure.bits, 14);
        assert_eq!(cal.supply_pressure.range_kpa, [-100.0, 1000.0]);
        assert_eq!(cal.angle.resolution_deg, ANGLE_DEG_PER_COUNT);
        // 1100 kPa over 16383 counts.
        assert!((s.chamber_pressure.kpa_per_count() - 0.067_142).abs() < 1e-6);
    }

    #[test]
    fn the_lag_is_the_angles_latency_beyond_the_pressures() {
        let mut s = SensorSheet::default();
        s.inclinometer.latency_samples = 3;
        s.chamber_pressure.latency_samples = 1;
        assert_eq!(s.angle_lag_samples(), 2);
        s.chamber_pressure.latency_samples = 5;
        assert_eq!(s.angle_lag_samples(), 0);
    }

    #[test]
    fn bad_values_name_the_dotted_field_and_the_value() {
        let check = |edit: &dyn Fn(&mut SensorSheet), field: &str, value: &str| {
            let mut s = SensorSheet::default();
            edit(&mut s);
            let e = s.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert_eq!(e.value, value, "{e}");
        };
        check(
            &|s| s.inclinometer.latency_samples = 17,
            "inclinometer.latency_samples",
            "17",
        );
        check(
            &|s| s.inclinometer.resolution_deg = 0.001,
            "inclinometer.resolution_deg",
            "0.001",
        );
        check(&|s| s.inclinometer.sign = 2, "inclinometer.sign", "2");
        check(
            &|s| s.supply_pressure.bits = 40,
            "supply_pressure.bits",
            "40",
        );
        check(
            &|s| s.chamber_pressure.range_kpa = [10.0, 5.0],
            "chamber_pressure.range_kpa",
            "[10, 5]",
        );
    }

    #[test]
    fn an_unknown_field_is_refused_naming_it() {
        let text = "[inclinometer]\nresolution_deg = 0.0054931640625\nlatency_samples = 1\n\
                    sign = 1\nzero_deg = 0.0\nnoise_deg = 0.05\n\
                    [chamber_pressure]\nbits = 14\nrange_kpa = [-100.0, 1000.0]\n\
                    latency_samples = 0\n\
                    [supply_pressure]\nbits = 14\nrange_kpa = [-100.0, 1000.0]\n\
                    latency_samples = 0\n";
        let err = frsba_config::from_str::<SensorSheet>(text, Path::new("sensors.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("sensors.toml") && err.contains("noise_deg"),
            "{err}"
        );
    }
}

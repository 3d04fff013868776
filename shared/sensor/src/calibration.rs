//! Counts → physical units.
//!
//! On the bench the inclinometer is mounted on the actuator tip in some orientation: which of
//! its axes is the bending angle is chosen where the WT931 frames are read
//! ([`crate::wt931::Axis`]); its sign, the raw reading at the straight (zero) pose and the
//! size of one count come from the sensors' data sheet ([`crate::SensorSheet`]), which the
//! simulator's sensors follow too.

use frsba_config::{Invalid, Validate, finite};
use serde::{Deserialize, Serialize};

use crate::SensorError;
use crate::readings::{ANGLE_DEG_PER_COUNT, PressureScale, RawReadings};

/// Mounting and scale of the inclinometer: `raw_deg = counts · resolution_deg`,
/// `angle_deg = sign · (raw_deg − zero_deg)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AngleCalibration {
    /// +1 if the raw axis increases with bending, −1 if it decreases.
    pub sign: i32,
    /// Raw reading at the straight pose, deg.
    pub zero_deg: f64,
    /// One count of the raw angle, deg (the WT931's 180/32768 when absent).
    #[serde(default = "wt931_resolution_deg")]
    pub resolution_deg: f64,
}

fn wt931_resolution_deg() -> f64 {
    ANGLE_DEG_PER_COUNT
}

impl Default for AngleCalibration {
    fn default() -> Self {
        Self {
            sign: 1,
            zero_deg: 0.0,
            resolution_deg: ANGLE_DEG_PER_COUNT,
        }
    }
}

impl AngleCalibration {
    /// The raw counts a device so mounted reports for the bending angle `angle_deg`: nearest
    /// count, saturated to the i16 range; NaN gives 0 (what the simulator's inclinometer puts
    /// on the wire, the inverse of [`Calibration::angle_deg`]).
    #[inline]
    pub fn counts_from_angle_deg(&self, angle_deg: f64) -> i16 {
        let raw_deg = self.zero_deg + f64::from(self.sign) * angle_deg;
        let counts = (raw_deg / self.resolution_deg).round();
        if counts.is_nan() {
            0
        } else {
            // `as` saturates at the i16 bounds.
            counts as i16
        }
    }
}

impl Validate for AngleCalibration {
    fn validate(&self) -> Result<(), Invalid> {
        if self.sign != 1 && self.sign != -1 {
            return Err(Invalid::new("sign", self.sign, "must be 1 or -1"));
        }
        finite("zero_deg", self.zero_deg)?;
        if !(self.resolution_deg.is_finite() && self.resolution_deg > 0.0) {
            return Err(Invalid::new(
                "resolution_deg",
                self.resolution_deg,
                "must be a finite number of degrees > 0",
            ));
        }
        Ok(())
    }
}

/// Calibration of the three channels (TOML tables `[angle]`, `[chamber_pressure]`,
/// `[supply_pressure]`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationConfig {
    pub angle: AngleCalibration,
    pub chamber_pressure: PressureScale,
    pub supply_pressure: PressureScale,
}

impl Validate for CalibrationConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.angle.validate().map_err(|e| e.within("angle"))?;
        self.chamber_pressure
            .validate()
            .map_err(|e| e.within("chamber_pressure"))?;
        self.supply_pressure
            .validate()
            .map_err(|e| e.within("supply_pressure"))
    }
}

/// Converts [`RawReadings`] into degrees and kPa gauge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    config: CalibrationConfig,
    sign: f64,
}

impl Calibration {
    /// Validates `config` (field names relative to the calibration table).
    pub fn new(config: &CalibrationConfig) -> Result<Self, SensorError> {
        config.validate()?;
        Ok(Self {
            config: *config,
            sign: f64::from(config.angle.sign),
        })
    }

    /// The configuration this calibration was built from.
    pub fn config(&self) -> &CalibrationConfig {
        &self.config
    }

    /// Bending angle, deg.
    #[inline]
    pub fn angle_deg(&self, angle_counts: i16) -> f64 {
        let raw_deg = f64::from(angle_counts) * self.config.angle.resolution_deg;
        self.sign * (raw_deg - self.config.angle.zero_deg)
    }

    /// `(angle_deg, chamber_kpa, supply_kpa)` of one sample; pressures in kPa gauge.
    #[inline]
    pub fn calibrate(&self, raw: &RawReadings) -> (f64, f64, f64) {
        (
            self.angle_deg(raw.angle_counts),
            self.config
                .chamber_pressure
                .kpa_from_counts(raw.chamber_pressure_counts),
            self.config
                .supply_pressure
                .kpa_from_counts(raw.supply_pressure_counts),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrates_by_hand() {
        let config = CalibrationConfig {
            angle: AngleCalibration {
                sign: -1,
                zero_deg: 10.0,
                ..AngleCalibration::default()
            },
            chamber_pressure: PressureScale {
                bits: 12,
                range_kpa: [0.0, 409.5],
            },
            supply_pressure: PressureScale::default(),
        };
        let cal = Calibration::new(&config).unwrap();
        let raw = RawReadings {
            time_s: 1.25,
            angle_counts: -8192, // raw −45°
            chamber_pressure_counts: 200,
            supply_pressure_counts: 16383,
        };
        let (angle, chamber, supply) = cal.calibrate(&raw);
        // −1 · (−45 − 10) = 55°.
        assert_eq!(angle, 55.0);
        // 409.5 kPa / 4095 counts = 0.1 kPa per count → 20 kPa.
        assert!((chamber - 20.0).abs() < 1e-12, "{chamber}");
        assert_eq!(supply, 1000.0);
    }

    /// The counts a mounted device reports invert to the angle within half a count, for
    /// either sign, a zero offset and another resolution; the WT931 default is the device law.
    #[test]
    fn counts_from_angle_invert_the_calibration() {
        for angle in [
            AngleCalibration::default(),
            AngleCalibration {
                sign: -1,
                zero_deg: 12.5,
                resolution_deg: 0.01,
            },
        ] {
            let cal = Calibration::new(&CalibrationConfig {
                angle,
                ..CalibrationConfig::default()
            })
            .unwrap();
            for deg in [0.0, 11.0, 37.123, 89.9] {
                let back = cal.angle_deg(angle.counts_from_angle_deg(deg));
                assert!((back - deg).abs() <= 0.5 * angle.resolution_deg + 1e-12);
            }
        }
        let wt931 = AngleCalibration::default();
        for deg in [-180.0, -45.0, 0.0, 11.0, 45.003, 180.0, f64::NAN] {
            assert_eq!(
                wt931.counts_from_angle_deg(deg),
                crate::readings::angle_counts_from_deg(deg)
            );
        }
    }

    #[test]
    fn rejects_bad_sign_with_dotted_field() {
        let mut config = CalibrationConfig::default();
        config.angle.sign = 0;
        let err = Calibration::new(&config).unwrap_err();
        let SensorError::Invalid(invalid) = err;
        assert_eq!(invalid.field, "angle.sign");
        assert_eq!(invalid.value, "0");
        config.angle.sign = 1;
        config.supply_pressure.bits = 0;
        let SensorError::Invalid(invalid) = Calibration::new(&config).unwrap_err();
        assert_eq!(invalid.field, "supply_pressure.bits");
    }

    #[test]
    fn parses_toml_and_rejects_unknown_fields() {
        let text = "[angle]\nsign = -1\nzero_deg = 2.5\n\
                    [chamber_pressure]\nbits = 14\nrange_kpa = [-100.0, 1000.0]\n\
                    [supply_pressure]\nbits = 12\nrange_kpa = [0.0, 1000.0]\n";
        let config: CalibrationConfig = toml::from_str(text).unwrap();
        assert_eq!(config.angle.sign, -1);
        assert_eq!(
            config.angle.resolution_deg, ANGLE_DEG_PER_COUNT,
            "WT931 when absent"
        );
        assert_eq!(config.supply_pressure.bits, 12);
        let bad = text.replace("zero_deg", "zero_degs");
        assert!(toml::from_str::<CalibrationConfig>(&bad).is_err());
    }
}

//! The raw readings of one control sample and the quantization laws of the devices.
//!
//! WT931 angles are signed 16-bit counts over ±180° (`deg = raw / 32768 · 180`), fixed by the
//! device. The pressure sensors (FESTO SPAN-like) are read as unsigned `bits`-bit ADC counts
//! spanning `range_kpa` linearly: count 0 is the low end, `2^bits − 1` the high end.

use frsba_config::{Invalid, Validate};
use serde::{Deserialize, Serialize};

/// Degrees per WT931 angle count: 180/32768.
pub const ANGLE_DEG_PER_COUNT: f64 = 180.0 / 32768.0;

/// What the sensors deliver for one control sample (an IPC message: fixed size, `Copy`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RawReadings {
    /// Sample instant, s (`k / sample_hz`).
    pub time_s: f64,
    /// Inclinometer bending-axis angle, WT931 raw counts (`deg = raw / 32768 · 180`).
    pub angle_counts: i16,
    /// Chamber pressure sensor, ADC counts.
    pub chamber_pressure_counts: u16,
    /// Supply pressure sensor, ADC counts.
    pub supply_pressure_counts: u16,
}

/// WT931 counts for an angle in degrees: rounded to the nearest count and saturated to the
/// i16 range (the device's ±180°); NaN gives 0.
#[inline]
pub fn angle_counts_from_deg(angle_deg: f64) -> i16 {
    let counts = (angle_deg / ANGLE_DEG_PER_COUNT).round();
    if counts.is_nan() {
        0
    } else {
        // `as` saturates at the i16 bounds.
        counts as i16
    }
}

/// Degrees from WT931 counts.
#[inline]
pub fn deg_from_angle_counts(counts: i16) -> f64 {
    f64::from(counts) * ANGLE_DEG_PER_COUNT
}

/// Linear ADC scale of a pressure sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureScale {
    /// ADC resolution, 2..=16 bits.
    pub bits: u32,
    /// Pressure at count 0 and at full scale, kPa gauge.
    pub range_kpa: [f64; 2],
}

impl Default for PressureScale {
    /// 14 bits over −100..1000 kPa (FESTO SPAN-like).
    fn default() -> Self {
        Self {
            bits: 14,
            range_kpa: [-100.0, 1000.0],
        }
    }
}

impl Validate for PressureScale {
    fn validate(&self) -> Result<(), Invalid> {
        if !(2..=16).contains(&self.bits) {
            return Err(Invalid::new("bits", self.bits, "must lie in [2, 16]"));
        }
        let [lo, hi] = self.range_kpa;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Invalid::new(
                "range_kpa",
                format!("[{lo}, {hi}]"),
                "must be finite with low < high",
            ));
        }
        Ok(())
    }
}

impl PressureScale {
    /// Largest count, `2^bits − 1`.
    #[inline]
    pub fn full_scale_counts(&self) -> u16 {
        let bits = self.bits.clamp(1, 16);
        ((1u32 << bits) - 1) as u16
    }

    /// Pressure step of one count, kPa.
    #[inline]
    pub fn kpa_per_count(&self) -> f64 {
        (self.range_kpa[1] - self.range_kpa[0]) / f64::from(self.full_scale_counts())
    }

    /// ADC counts for `pressure_kpa`: nearest count, clamped to the range; NaN gives 0.
    #[inline]
    pub fn counts_from_kpa(&self, pressure_kpa: f64) -> u16 {
        let full = self.full_scale_counts();
        let counts = ((pressure_kpa - self.range_kpa[0]) / self.kpa_per_count()).round();
        if counts.is_nan() {
            0
        } else {
            counts.clamp(0.0, f64::from(full)) as u16
        }
    }

    /// Pressure in kPa for ADC counts (counts above full scale read as full scale).
    #[inline]
    pub fn kpa_from_counts(&self, counts: u16) -> f64 {
        let c = counts.min(self.full_scale_counts());
        self.range_kpa[0] + f64::from(c) * self.kpa_per_count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_counts_round_trip_and_saturate() {
        assert_eq!(ANGLE_DEG_PER_COUNT, 0.005_493_164_062_5);
        assert_eq!(angle_counts_from_deg(0.0), 0);
        // 45° = 8192 counts exactly; 45.003° is 0.55 counts more → 8193.
        assert_eq!(angle_counts_from_deg(45.0), 8192);
        assert_eq!(angle_counts_from_deg(45.003), 8193);
        assert_eq!(angle_counts_from_deg(-90.0), -16384);
        assert_eq!(angle_counts_from_deg(180.0), i16::MAX);
        assert_eq!(angle_counts_from_deg(-180.0), i16::MIN);
        assert_eq!(angle_counts_from_deg(500.0), i16::MAX);
        assert_eq!(angle_counts_from_deg(f64::NAN), 0);
        assert_eq!(deg_from_angle_counts(8192), 45.0);
        for c in [-32768i16, -1, 0, 1, 1234, 32767] {
            assert_eq!(angle_counts_from_deg(deg_from_angle_counts(c)), c);
        }
    }

    #[test]
    fn pressure_scale_by_hand() {
        let s = PressureScale::default();
        assert_eq!(s.full_scale_counts(), 16383);
        // 1100 kPa / 16383 counts = 0.0671428 kPa per count.
        assert!((s.kpa_per_count() - 0.067_142_769_944_454_62).abs() < 1e-15);
        // 0 kPa → 100/0.0671428 = 1489.36 → 1489.
        assert_eq!(s.counts_from_kpa(0.0), 1489);
        assert_eq!(s.counts_from_kpa(-100.0), 0);
        assert_eq!(s.counts_from_kpa(1000.0), 16383);
        assert_eq!(s.counts_from_kpa(-500.0), 0);
        assert_eq!(s.counts_from_kpa(5000.0), 16383);
        assert_eq!(s.counts_from_kpa(f64::NAN), 0);
        assert!((s.kpa_from_counts(1489) - (-0.024_415_552_707_068_86)).abs() < 1e-9);
        assert_eq!(s.kpa_from_counts(u16::MAX), 1000.0);
        // Quantization error is at most half a count.
        for i in 0..2000 {
            let p = -100.0 + 0.55 * f64::from(i);
            let back = s.kpa_from_counts(s.counts_from_kpa(p));
            assert!((back - p).abs() <= 0.5 * s.kpa_per_count() + 1e-12);
        }
    }

    #[test]
    fn pressure_scale_validation_names_the_field() {
        let bad_bits = PressureScale {
            bits: 20,
            ..PressureScale::default()
        };
        assert_eq!(bad_bits.validate().unwrap_err().field, "bits");
        let bad_range = PressureScale {
            bits: 12,
            range_kpa: [10.0, -10.0],
        };
        let err = bad_range.validate().unwrap_err();
        assert_eq!(err.field, "range_kpa");
        assert_eq!(err.value, "[10, -10]");
        assert!(PressureScale::default().validate().is_ok());
    }
}

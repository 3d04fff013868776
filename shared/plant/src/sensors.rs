//! Sensor models: truth → what the devices would put on the wire.
//!
//! The devices are the ones the sensors' data sheet describes ([`SensorSheet`],
//! `config/sensors.toml`); only their noise is the simulated hardware's own
//! ([`SensorConfig`], `plant.toml [sensors.*]`). Inclinometer: truth + N(0, σ), mounted as the
//! sheet says, quantized to counts of its resolution, delivered `latency_samples` samples late.
//! Pressure sensors: truth + N(0, σ), quantized to `bits` over `range_kpa` and clamped, with
//! their own latency. The quantization laws are frsba-sensor's, so the acquisition core's
//! calibration from the same sheet inverts exactly what is simulated here.
//!
//! Noise: one ChaCha8 generator per sensor, all seeded from `noise.seed` on separate streams
//! (0 = inclinometer, 1 = chamber, 2 = supply). Same seed → same readings bit for bit, and
//! changing one sensor's σ does not change the others' noise sequences. With
//! `noise.enabled = false` nothing is drawn.

use frsba_config::{Invalid, Validate};
use frsba_sensor::{AngleCalibration, PressureScale, SensorSheet};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub use frsba_sensor::RawReadings;

use crate::PlantError;
use crate::config::{MAX_LATENCY_SAMPLES, NoiseConfig, SensorConfig};
use crate::plant::TruthState;

const RING: usize = MAX_LATENCY_SAMPLES as usize + 1;

/// Fixed-size delay line.
#[derive(Debug, Clone)]
struct Delay<T: Copy> {
    buf: [T; RING],
    len: usize,
    head: usize,
    primed: bool,
}

impl<T: Copy + Default> Delay<T> {
    fn new(latency_samples: u32) -> Self {
        Self {
            buf: [T::default(); RING],
            len: (latency_samples as usize).min(MAX_LATENCY_SAMPLES as usize) + 1,
            head: 0,
            primed: false,
        }
    }

    /// Push this sample's value; returns the value from `latency` samples ago (the first
    /// value until the line has filled).
    #[inline]
    fn push(&mut self, value: T) -> T {
        if !self.primed {
            self.buf[..self.len].fill(value);
            self.primed = true;
        }
        self.buf[self.head] = value;
        self.head = (self.head + 1) % self.len;
        self.buf[self.head]
    }
}

/// The three simulated sensors.
#[derive(Debug, Clone)]
pub struct SensorModel {
    noise_enabled: bool,
    angle_sigma_deg: f64,
    chamber_sigma_kpa: f64,
    supply_sigma_kpa: f64,
    angle_scale: AngleCalibration,
    chamber_scale: PressureScale,
    supply_scale: PressureScale,
    rngs: [ChaCha8Rng; 3],
    angle_delay: Delay<i16>,
    chamber_delay: Delay<u16>,
    supply_delay: Delay<u16>,
}

impl SensorModel {
    /// The devices of the data sheet `sheet` with the noise levels `config` and the noise
    /// switch and seed `noise`.
    pub fn new(
        config: &SensorConfig,
        sheet: &SensorSheet,
        noise: &NoiseConfig,
    ) -> Result<Self, PlantError> {
        config
            .validate()
            .map_err(|e: Invalid| PlantError::Invalid(e.within("sensors")))?;
        sheet.validate().map_err(PlantError::SensorSheet)?;
        let rng = |stream: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(noise.seed);
            r.set_stream(stream);
            r
        };
        Ok(Self {
            noise_enabled: noise.enabled,
            angle_sigma_deg: config.inclinometer.noise_deg,
            chamber_sigma_kpa: config.chamber_pressure.noise_kpa,
            supply_sigma_kpa: config.supply_pressure.noise_kpa,
            angle_scale: sheet.inclinometer.calibration(),
            chamber_scale: sheet.chamber_pressure.scale(),
            supply_scale: sheet.supply_pressure.scale(),
            rngs: [rng(0), rng(1), rng(2)],
            angle_delay: Delay::new(sheet.inclinometer.latency_samples),
            chamber_delay: Delay::new(sheet.chamber_pressure.latency_samples),
            supply_delay: Delay::new(sheet.supply_pressure.latency_samples),
        })
    }

    #[inline]
    fn noise(&mut self, sensor: usize, sigma: f64) -> f64 {
        if self.noise_enabled {
            let n: f64 = self.rngs[sensor].sample(StandardNormal);
            sigma * n
        } else {
            0.0
        }
    }

    /// Readings of one control sample (call once per sample, in order).
    pub fn sample(&mut self, truth: &TruthState) -> RawReadings {
        let angle_deg = truth.angle_deg + self.noise(0, self.angle_sigma_deg);
        let chamber_kpa = truth.pressure_kpa + self.noise(1, self.chamber_sigma_kpa);
        let supply_kpa = truth.supply_kpa + self.noise(2, self.supply_sigma_kpa);
        RawReadings {
            time_s: truth.time_s,
            angle_counts: self
                .angle_delay
                .push(self.angle_scale.counts_from_angle_deg(angle_deg)),
            chamber_pressure_counts: self
                .chamber_delay
                .push(self.chamber_scale.counts_from_kpa(chamber_kpa)),
            supply_pressure_counts: self
                .supply_delay
                .push(self.supply_scale.counts_from_kpa(supply_kpa)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlantConfig;
    use frsba_sensor::{Calibration, angle_counts_from_deg, deg_from_angle_counts};

    fn sheet() -> SensorSheet {
        SensorSheet::default()
    }

    fn truth(time_s: f64, angle_deg: f64, pressure_kpa: f64) -> TruthState {
        TruthState {
            time_s,
            angle_deg,
            pressure_kpa,
            supply_kpa: 250.0,
            ..TruthState::default()
        }
    }

    #[test]
    fn without_noise_readings_are_quantized_truth_with_latency() {
        let c = PlantConfig::default().without_noise();
        let mut s = SensorModel::new(&c.sensors, &sheet(), &c.noise).unwrap();
        // Inclinometer latency 1: sample k reports the angle of sample k − 1 (the first
        // sample reports itself).
        let r0 = s.sample(&truth(0.0, 10.0, 20.0));
        assert_eq!(r0.angle_counts, angle_counts_from_deg(10.0));
        let r1 = s.sample(&truth(0.005, 11.0, 21.0));
        assert_eq!(r1.time_s, 0.005);
        assert_eq!(r1.angle_counts, angle_counts_from_deg(10.0));
        assert_eq!(
            r1.chamber_pressure_counts,
            sheet().chamber_pressure.scale().counts_from_kpa(21.0)
        );
        let r2 = s.sample(&truth(0.010, 12.0, 22.0));
        assert_eq!(r2.angle_counts, angle_counts_from_deg(11.0));
        // 11° = 2002.49 counts → 2002; back to 10.9973°.
        assert_eq!(r2.angle_counts, 2002);
        assert!((deg_from_angle_counts(2002) - 10.997_314_453_125).abs() < 1e-12);
    }

    #[test]
    fn longer_latency_and_pressure_latency() {
        let c = PlantConfig::default().without_noise();
        let mut sh = sheet();
        sh.inclinometer.latency_samples = 3;
        sh.chamber_pressure.latency_samples = 2;
        let mut s = SensorModel::new(&c.sensors, &sh, &c.noise).unwrap();
        let scale = sh.chamber_pressure.scale();
        let mut out = Vec::new();
        for k in 0..8 {
            out.push(s.sample(&truth(
                f64::from(k) * 0.005,
                f64::from(k),
                10.0 * f64::from(k),
            )));
        }
        for k in 0..8usize {
            let src_angle = k.saturating_sub(3) as f64;
            let src_p = 10.0 * k.saturating_sub(2) as f64;
            assert_eq!(
                out[k].angle_counts,
                angle_counts_from_deg(src_angle),
                "k {k}"
            );
            assert_eq!(
                out[k].chamber_pressure_counts,
                scale.counts_from_kpa(src_p),
                "k {k}"
            );
            assert_eq!(out[k].supply_pressure_counts, scale.counts_from_kpa(250.0));
        }
    }

    #[test]
    fn noise_statistics_match_sigma_and_calibration_inverts() {
        let c = PlantConfig::default();
        let mut s = SensorModel::new(&c.sensors, &sheet(), &c.noise).unwrap();
        let cal = Calibration::new(&sheet().calibration()).unwrap();
        let n = 20_000;
        let (mut sa, mut saa, mut sp, mut spp) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..n {
            let r = s.sample(&truth(f64::from(k) * 0.005, 30.0, 60.0));
            let (angle, chamber, supply) = cal.calibrate(&r);
            assert!((supply - 250.0).abs() < 2.0);
            sa += angle - 30.0;
            saa += (angle - 30.0).powi(2);
            sp += chamber - 60.0;
            spp += (chamber - 60.0).powi(2);
        }
        let nf = f64::from(n);
        let angle_sd = (saa / nf - (sa / nf).powi(2)).sqrt();
        let p_sd = (spp / nf - (sp / nf).powi(2)).sqrt();
        // σ_angle = 0.05° with 0.0055° quantization: sd ≈ √(0.05² + 0.0055²/12) = 0.05003.
        assert!((angle_sd - 0.05).abs() < 0.002, "{angle_sd}");
        assert!((sa / nf).abs() < 0.002);
        // σ_p = 0.2 kPa with 0.067 kPa quantization: ≈ 0.2009.
        assert!((p_sd - 0.2009).abs() < 0.008, "{p_sd}");
        assert!((sp / nf).abs() < 0.01);
    }

    #[test]
    fn same_seed_same_readings_other_seed_other_readings() {
        let c = PlantConfig::default();
        let run = |seed: u64| {
            let mut noise = c.noise.clone();
            noise.seed = seed;
            let mut s = SensorModel::new(&c.sensors, &sheet(), &noise).unwrap();
            (0..500)
                .map(|k| s.sample(&truth(f64::from(k) * 0.005, 45.0, 80.0)))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn sensors_have_independent_streams() {
        // Silencing the inclinometer must not change the pressure noise sequence.
        let c = PlantConfig::default();
        let mut quiet_angle = c.sensors.clone();
        quiet_angle.inclinometer.noise_deg = 0.0;
        let mut a = SensorModel::new(&c.sensors, &sheet(), &c.noise).unwrap();
        let mut b = SensorModel::new(&quiet_angle, &sheet(), &c.noise).unwrap();
        for k in 0..200 {
            let t = truth(f64::from(k) * 0.005, 45.0, 80.0);
            let (ra, rb) = (a.sample(&t), b.sample(&t));
            assert_eq!(ra.chamber_pressure_counts, rb.chamber_pressure_counts);
            assert_eq!(ra.supply_pressure_counts, rb.supply_pressure_counts);
            assert_eq!(rb.angle_counts, angle_counts_from_deg(45.0));
        }
    }

    #[test]
    fn pressure_readings_clamp_to_the_range() {
        let c = PlantConfig::default().without_noise();
        let mut s = SensorModel::new(&c.sensors, &sheet(), &c.noise).unwrap();
        let r = s.sample(&truth(0.0, 0.0, 5000.0));
        assert_eq!(r.chamber_pressure_counts, 16383);
        let r = s.sample(&truth(0.005, 0.0, -300.0));
        assert_eq!(r.chamber_pressure_counts, 0);
    }

    #[test]
    fn invalid_sensor_config_names_the_dotted_field() {
        let c = PlantConfig::default();
        let mut sensors = c.sensors.clone();
        sensors.chamber_pressure.noise_kpa = -1.0;
        let PlantError::Invalid(e) = SensorModel::new(&sensors, &sheet(), &c.noise).unwrap_err()
        else {
            panic!("wrong error")
        };
        assert_eq!(e.field, "sensors.chamber_pressure.noise_kpa");
        let mut bad = sheet();
        bad.inclinometer.latency_samples = 17;
        let PlantError::SensorSheet(e) = SensorModel::new(&c.sensors, &bad, &c.noise).unwrap_err()
        else {
            panic!("wrong error")
        };
        assert_eq!(e.field, "inclinometer.latency_samples");
    }

    /// A mounting with the axis reversed and offset, and another resolution: the readings are
    /// what that device reports, and acquisition with the same sheet gets the angle back.
    #[test]
    fn the_sheets_mounting_and_resolution_are_simulated() {
        let c = PlantConfig::default().without_noise();
        let mut sh = sheet();
        sh.inclinometer.sign = -1;
        sh.inclinometer.zero_deg = 20.0;
        sh.inclinometer.resolution_deg = 0.01;
        sh.inclinometer.latency_samples = 0;
        let mut s = SensorModel::new(&c.sensors, &sh, &c.noise).unwrap();
        let r = s.sample(&truth(0.0, 35.0, 10.0));
        // raw = 20 − 35 = −15° = −1500 counts of 0.01°.
        assert_eq!(r.angle_counts, -1500);
        let cal = Calibration::new(&sh.calibration()).unwrap();
        assert!((cal.angle_deg(r.angle_counts) - 35.0).abs() < 1e-12);
    }
}

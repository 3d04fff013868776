//! The simulated plant's configuration (`config/plant.toml`).
//!
//! Every physical effect the truth model adds on top of the paper's model (Eq. 4–6) has its
//! own `enabled` switch and strength, so a study can compare "the paper's model" with "the
//! realistic truth" by flipping switches ([`PlantConfig::linear`], [`PlantConfig::without_noise`])
//! instead of editing numbers. Values and sources: SPEC.md §3 (the defaults of the reference
//! study); `Default` equals the shipped `config/plant.toml` (a test checks this).

use std::path::Path;

use frsba_config::{ConfigError, Invalid, Validate, finite, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::board;

/// Longest sensor latency the fixed-size delay lines hold, samples (the data sheet's limit).
pub const MAX_LATENCY_SAMPLES: u32 = frsba_sensor::MAX_LATENCY_SAMPLES;

/// The whole simulated plant.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    pub actuator: ActuatorConfig,
    pub chamber: ChamberConfig,
    pub valves: ValvesConfig,
    pub supply: SupplyConfig,
    pub sensors: SensorConfig,
    pub noise: NoiseConfig,
    pub integrator: IntegratorConfig,
}

/// Bending dynamics: θ̈ = −a0·spring(θ) − a1·θ̇ + b0·Pv − a0·θh·h − a0·β(θ − z).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Stiffness, s⁻² (ωn² ; 400 → ωn ≈ 3.2 Hz).
    pub a0: f64,
    /// Damping, s⁻¹ (28 → ζ ≈ 0.7).
    pub a1: f64,
    /// Pressure gain, deg/(kPa·s²) (360 → 0.9 deg/kPa static).
    pub b0: f64,
    pub stiffening: StiffeningConfig,
    pub hysteresis: HysteresisConfig,
    pub viscoelastic: ViscoelasticConfig,
}

/// Spring a0·[θ + cs·((θ − θc)² − θc²)/90]: softer than linear below θc, stiffer above.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StiffeningConfig {
    pub enabled: bool,
    /// Strength, dimensionless.
    pub cs: f64,
    /// Angle where the local stiffness equals a0, deg.
    pub theta_c_deg: f64,
}

/// Dahl-type hysteresis: force −a0·θh·h, ḣ = (θ̇ − |θ̇|·h)/θw, |h| ≤ 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HysteresisConfig {
    pub enabled: bool,
    /// Half-width of the hysteresis loop in angle, deg.
    pub theta_h_deg: f64,
    /// Angle travel over which h saturates after a reversal, deg.
    pub theta_w_deg: f64,
}

/// Maxwell branch: force −a0·β(θ − z), ż = (θ − z)/τ (slow creep after a step).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViscoelasticConfig {
    pub enabled: bool,
    /// Branch stiffness relative to a0, dimensionless.
    pub beta: f64,
    /// Relaxation time, s.
    pub tau_s: f64,
}

/// Chamber (actuator + tubing), isothermal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChamberConfig {
    /// Effective volume at θ = 0, mL.
    pub volume_ml: f64,
    /// Gas temperature, K.
    pub temperature_k: f64,
    pub volume_growth: VolumeGrowthConfig,
}

/// V = V0·(1 + cv·θ/90), with the −P·dV/dt term in the pressure equation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VolumeGrowthConfig {
    pub enabled: bool,
    /// Relative volume growth per 90° of bending, dimensionless.
    pub cv: f64,
}

/// The two on/off valves (MAC BV108-like).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValvesConfig {
    /// Effective orifice area Cf·Av of the charging valve, m².
    pub charge_cf_av_m2: f64,
    /// Effective orifice area Cf·Av of the exhaust valve, m².
    pub exhaust_cf_av_m2: f64,
    /// Delay from coil on to the valve open, s (a shorter pulse never opens it).
    pub t_open_s: f64,
    /// Delay from coil off to the valve closed, s.
    pub t_close_s: f64,
    /// The simulated valve-driver board's watchdog: both coils off after this many control
    /// periods without a coil schedule (1..=50; `board::SimulatedBoard`). Until then a coil
    /// keeps its last state, as a real coil does when nobody refreshes it.
    #[serde(default = "default_board_watchdog_periods")]
    pub board_watchdog_periods: u32,
}

fn default_board_watchdog_periods() -> u32 {
    2
}

/// Regulated supply: Ps(t) = pressure_kpa + ripple_kpa·sin(2π·ripple_hz·t).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupplyConfig {
    /// Regulator set point, kPa gauge.
    pub pressure_kpa: f64,
    /// Slow ripple amplitude, kPa (off when `noise.enabled = false`).
    #[serde(default = "default_ripple_kpa")]
    pub ripple_kpa: f64,
    /// Ripple frequency, Hz.
    #[serde(default = "default_ripple_hz")]
    pub ripple_hz: f64,
}

fn default_ripple_kpa() -> f64 {
    1.0
}

fn default_ripple_hz() -> f64 {
    0.1
}

/// The noise of the three simulated sensors. What the devices are otherwise — resolution,
/// ADC, range, latency, mounting — is the sensors' data sheet (`config/sensors.toml`,
/// [`frsba_sensor::SensorSheet`]), which the simulated sensors follow and which acquisition
/// and identification read too; the noise is the simulated hardware's alone.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    pub inclinometer: InclinometerConfig,
    pub chamber_pressure: PressureSensorConfig,
    pub supply_pressure: PressureSensorConfig,
}

/// The inclinometer's noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InclinometerConfig {
    /// Standard deviation of the angle noise, deg.
    pub noise_deg: f64,
}

/// A pressure sensor's noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureSensorConfig {
    /// Standard deviation of the noise, kPa.
    pub noise_kpa: f64,
}

/// One switch for all randomness-like disturbances (sensor noise and supply ripple).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    pub enabled: bool,
    /// Seed of the sensor-noise generator (ChaCha8, one stream per sensor).
    pub seed: u64,
}

/// Numerical integration between switching instants (RK4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegratorConfig {
    /// Largest RK4 step inside a smooth segment, s.
    pub max_step_s: f64,
    /// Segments shorter than this are skipped (state held), s.
    #[serde(default = "default_min_segment_s")]
    pub min_segment_s: f64,
}

fn default_min_segment_s() -> f64 {
    1e-12
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        Self {
            a0: 400.0,
            a1: 28.0,
            b0: 360.0,
            stiffening: StiffeningConfig::default(),
            hysteresis: HysteresisConfig::default(),
            viscoelastic: ViscoelasticConfig::default(),
        }
    }
}

impl Default for StiffeningConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            cs: 0.5,
            theta_c_deg: 35.0,
        }
    }
}

impl Default for HysteresisConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            theta_h_deg: 0.5,
            theta_w_deg: 1.0,
        }
    }
}

impl Default for ViscoelasticConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            beta: 0.02,
            tau_s: 0.5,
        }
    }
}

impl Default for ChamberConfig {
    fn default() -> Self {
        Self {
            volume_ml: 60.0,
            temperature_k: 293.15,
            volume_growth: VolumeGrowthConfig::default(),
        }
    }
}

impl Default for VolumeGrowthConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            cv: 0.1,
        }
    }
}

impl Default for ValvesConfig {
    fn default() -> Self {
        Self {
            charge_cf_av_m2: 3.5e-7,
            exhaust_cf_av_m2: 3.5e-7,
            t_open_s: 0.003,
            t_close_s: 0.0015,
            board_watchdog_periods: default_board_watchdog_periods(),
        }
    }
}

impl Default for SupplyConfig {
    fn default() -> Self {
        Self {
            pressure_kpa: 250.0,
            ripple_kpa: default_ripple_kpa(),
            ripple_hz: default_ripple_hz(),
        }
    }
}

impl Default for InclinometerConfig {
    fn default() -> Self {
        Self { noise_deg: 0.05 }
    }
}

impl Default for PressureSensorConfig {
    fn default() -> Self {
        Self { noise_kpa: 0.2 }
    }
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            seed: 1,
        }
    }
}

impl Default for IntegratorConfig {
    fn default() -> Self {
        Self {
            max_step_s: 0.002,
            min_segment_s: default_min_segment_s(),
        }
    }
}

impl PlantConfig {
    /// Read, parse and validate a plant file; errors name the file, the field and the value.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        frsba_config::load(path)
    }

    /// The same plant with every nonlinear effect off (stiffening, hysteresis,
    /// viscoelasticity, volume growth): the truth is then exactly the paper's Eq. 4–6 model.
    #[must_use]
    pub fn linear(&self) -> Self {
        let mut c = self.clone();
        c.actuator.stiffening.enabled = false;
        c.actuator.hysteresis.enabled = false;
        c.actuator.viscoelastic.enabled = false;
        c.chamber.volume_growth.enabled = false;
        c
    }

    /// The same plant without sensor noise and supply ripple.
    #[must_use]
    pub fn without_noise(&self) -> Self {
        let mut c = self.clone();
        c.noise.enabled = false;
        c
    }
}

impl Validate for PlantConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.actuator.validate().map_err(|e| e.within("actuator"))?;
        self.chamber.validate().map_err(|e| e.within("chamber"))?;
        self.valves.validate().map_err(|e| e.within("valves"))?;
        self.supply.validate().map_err(|e| e.within("supply"))?;
        self.sensors.validate().map_err(|e| e.within("sensors"))?;
        self.integrator
            .validate()
            .map_err(|e| e.within("integrator"))
    }
}

impl Validate for ActuatorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("a0", self.a0)?;
        non_negative("a1", self.a1)?;
        finite("b0", self.b0)?;
        self.stiffening
            .validate()
            .map_err(|e| e.within("stiffening"))?;
        self.hysteresis
            .validate()
            .map_err(|e| e.within("hysteresis"))?;
        self.viscoelastic
            .validate()
            .map_err(|e| e.within("viscoelastic"))
    }
}

impl Validate for StiffeningConfig {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("cs", self.cs)?;
        non_negative("theta_c_deg", self.theta_c_deg)?;
        // Local stiffness at θ = 0 is a0·(1 − 2·cs·θc/90); it must stay positive.
        if self.enabled && 2.0 * self.cs * self.theta_c_deg >= 90.0 {
            return Err(Invalid::new(
                "cs",
                self.cs,
                format!(
                    "with theta_c_deg = {} the spring is not stiff at rest \
                     (needs cs * theta_c_deg < 45)",
                    self.theta_c_deg
                ),
            ));
        }
        Ok(())
    }
}

impl Validate for HysteresisConfig {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("theta_h_deg", self.theta_h_deg)?;
        positive("theta_w_deg", self.theta_w_deg)
    }
}

impl Validate for ViscoelasticConfig {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("beta", self.beta)?;
        positive("tau_s", self.tau_s)
    }
}

impl Validate for ChamberConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("volume_ml", self.volume_ml)?;
        positive("temperature_k", self.temperature_k)?;
        in_range("cv", self.volume_growth.cv, 0.0, 1.0).map_err(|e| e.within("volume_growth"))
    }
}

impl Validate for ValvesConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("charge_cf_av_m2", self.charge_cf_av_m2)?;
        positive("exhaust_cf_av_m2", self.exhaust_cf_av_m2)?;
        in_range("t_open_s", self.t_open_s, 0.0, 1.0)?;
        in_range("t_close_s", self.t_close_s, 0.0, 1.0)?;
        if !(1..=board::MAX_WATCHDOG_PERIODS).contains(&self.board_watchdog_periods) {
            return Err(Invalid::new(
                "board_watchdog_periods",
                self.board_watchdog_periods,
                format!(
                    "must be 1..={} control periods",
                    board::MAX_WATCHDOG_PERIODS
                ),
            ));
        }
        Ok(())
    }
}

impl Validate for SupplyConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("pressure_kpa", self.pressure_kpa)?;
        in_range("ripple_kpa", self.ripple_kpa, 0.0, self.pressure_kpa)?;
        non_negative("ripple_hz", self.ripple_hz)
    }
}

impl Validate for SensorConfig {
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

impl Validate for InclinometerConfig {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("noise_deg", self.noise_deg)
    }
}

impl Validate for PressureSensorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("noise_kpa", self.noise_kpa)
    }
}

impl Validate for IntegratorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("max_step_s", self.max_step_s, 1e-7, 0.005)?;
        in_range("min_segment_s", self.min_segment_s, 0.0, 1e-6)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn shipped_path() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/plant.toml")
    }

    /// A file in the system temp dir, unique per test, removed on drop.
    struct TempFile(PathBuf);

    impl TempFile {
        fn new(name: &str, text: &str) -> Self {
            let path =
                std::env::temp_dir().join(format!("frsba-plant-{}-{name}", std::process::id()));
            std::fs::write(&path, text).unwrap();
            Self(path)
        }
    }

    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    #[test]
    fn shipped_file_loads_and_equals_default() {
        let loaded = PlantConfig::load(&shipped_path()).unwrap();
        assert_eq!(loaded, PlantConfig::default());
        assert!(PlantConfig::default().validate().is_ok());
    }

    #[test]
    fn negative_volume_names_file_field_and_value() {
        let text = std::fs::read_to_string(shipped_path()).unwrap();
        let bad = text.replace("volume_ml = 60.0", "volume_ml = -60.0");
        assert_ne!(bad, text, "the shipped file must spell volume_ml = 60.0");
        let file = TempFile::new("negative-volume.toml", &bad);
        let msg = PlantConfig::load(&file.0).unwrap_err().to_string();
        assert!(msg.contains(&file.0.display().to_string()), "{msg}");
        assert!(msg.contains("field `chamber.volume_ml` = -60"), "{msg}");
    }

    #[test]
    fn unknown_field_names_file_field_and_value() {
        let text = std::fs::read_to_string(shipped_path()).unwrap();
        let bad = text.replace("cv = 0.1", "cv = 0.1\ncv_typo = 7.5");
        let file = TempFile::new("unknown-field.toml", &bad);
        let msg = PlantConfig::load(&file.0).unwrap_err().to_string();
        assert!(msg.contains(&file.0.display().to_string()), "{msg}");
        assert!(msg.contains("cv_typo"), "{msg}");
        assert!(msg.contains("cv_typo = 7.5"), "{msg}");
    }

    #[test]
    fn nested_fields_are_named_by_dotted_path() {
        let mut c = PlantConfig::default();
        c.actuator.hysteresis.theta_w_deg = 0.0;
        assert_eq!(
            c.validate().unwrap_err().field,
            "actuator.hysteresis.theta_w_deg"
        );
        let mut c = PlantConfig::default();
        c.sensors.supply_pressure.noise_kpa = -0.2;
        let e = c.validate().unwrap_err();
        assert_eq!(e.field, "sensors.supply_pressure.noise_kpa");
        assert_eq!(e.value, "-0.2");
        for periods in [0, board::MAX_WATCHDOG_PERIODS + 1] {
            let mut c = PlantConfig::default();
            c.valves.board_watchdog_periods = periods;
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, "valves.board_watchdog_periods");
            assert_eq!(e.value, periods.to_string());
        }
        let mut c = PlantConfig::default();
        c.actuator.stiffening.cs = 2.0;
        assert_eq!(c.validate().unwrap_err().field, "actuator.stiffening.cs");
        let mut c = PlantConfig::default();
        c.chamber.volume_growth.cv = -0.1;
        assert_eq!(c.validate().unwrap_err().field, "chamber.volume_growth.cv");
        let mut c = PlantConfig::default();
        c.valves.exhaust_cf_av_m2 = f64::NAN;
        assert_eq!(c.validate().unwrap_err().field, "valves.exhaust_cf_av_m2");
        let mut c = PlantConfig::default();
        c.integrator.max_step_s = 0.0;
        assert_eq!(c.validate().unwrap_err().field, "integrator.max_step_s");
    }

    #[test]
    fn switches_turn_effects_and_noise_off() {
        let base = PlantConfig::default();
        let lin = base.linear();
        assert!(!lin.actuator.stiffening.enabled);
        assert!(!lin.actuator.hysteresis.enabled);
        assert!(!lin.actuator.viscoelastic.enabled);
        assert!(!lin.chamber.volume_growth.enabled);
        assert!(lin.noise.enabled);
        assert_eq!(lin.actuator.stiffening.cs, base.actuator.stiffening.cs);
        let quiet = base.without_noise();
        assert!(!quiet.noise.enabled);
        assert!(quiet.actuator.hysteresis.enabled);
    }

    #[test]
    fn optional_fields_take_their_defaults() {
        let text = std::fs::read_to_string(shipped_path()).unwrap();
        let trimmed: String = text
            .lines()
            .filter(|l| {
                !l.starts_with("ripple_kpa")
                    && !l.starts_with("ripple_hz")
                    && !l.starts_with("min_segment_s")
            })
            .map(|l| format!("{l}\n"))
            .collect();
        let c: PlantConfig = toml::from_str(&trimmed).unwrap();
        assert_eq!(c, PlantConfig::default());
    }

    /// A plant file written before the sensors' data sheet had its own file names the field
    /// that moved.
    #[test]
    fn a_data_sheet_field_in_the_plant_file_is_refused_by_name() {
        let text = std::fs::read_to_string(shipped_path()).unwrap();
        let old = text.replace("noise_kpa = 0.2", "noise_kpa = 0.2\nbits = 14");
        let file = TempFile::new("old-sensors.toml", &old);
        let msg = PlantConfig::load(&file.0).unwrap_err().to_string();
        assert!(msg.contains("bits"), "{msg}");
    }
}

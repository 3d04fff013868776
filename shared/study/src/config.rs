//! The study's own configuration (`config/study.toml`): timing, the identification protocol, the
//! valve bench, the a-priori model knowledge, and which runs make up the comparison.
//!
//! The plant, the controllers, the identification options and the trajectories each have their
//! own file; [`ConfigSet`] loads them all from one directory so every command sees the same set.

use std::path::{Path, PathBuf};

use frsba_config::{ConfigError, Invalid, Validate, bounds_contain, in_range, positive};
use frsba_control::ControlConfig;
use frsba_ident::{SrivcOptions, ValveFitOptions};
use frsba_plant::PlantConfig;
use frsba_sensor::RateEstimatorConfig;
use frsba_signal::{MultisineSpec, TrajectorySet};
use frsba_valve::SafetyConfig;
use serde::{Deserialize, Serialize};

/// Sampling and PWM timing shared by every run.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingConfig {
    /// Control and sensor rate, Hz (the paper: Ts = 5 ms).
    pub sample_hz: f64,
    /// PWM carrier of both valves, Hz (the paper: 60 Hz).
    pub carrier_hz: f64,
}

impl TimingConfig {
    pub fn sample_time_s(&self) -> f64 {
        1.0 / self.sample_hz
    }
}

impl Validate for TimingConfig {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("sample_hz", self.sample_hz, 1.0, 10_000.0)?;
        in_range("carrier_hz", self.carrier_hz, 1.0, 1_000.0)
    }
}

/// One multi-sine excitation data set (Data 1 or Data 2).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationConfig {
    pub duration_s: f64,
    /// The desired-pressure multi-sine the inner pressure loop tracks.
    pub signal: MultisineSpec,
}

impl Validate for ExcitationConfig {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("duration_s", self.duration_s, 1.0, 36_000.0)?;
        self.signal.validate().map_err(|e| e.within("signal"))
    }
}

/// Valve-compensation experiment: duty grid at fixed chamber pressures (paper Fig. 4).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveBenchConfig {
    /// Chamber pressures held during the test, kPa gauge.
    pub conditions_kpa: Vec<f64>,
    /// Duty grid step (0.01 → 101 points from 0 to 1).
    pub duty_step: f64,
    /// Carrier periods discarded before measuring each grid point.
    pub settle_periods: u32,
    /// Carrier periods averaged for each grid point.
    pub measure_periods: u32,
}

impl Validate for ValveBenchConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if self.conditions_kpa.is_empty() {
            return Err(Invalid::new(
                "conditions_kpa",
                "[]",
                "needs at least one pressure",
            ));
        }
        for (i, p) in self.conditions_kpa.iter().enumerate() {
            in_range(&format!("conditions_kpa[{i}]"), *p, 0.0, 240.0)?;
        }
        in_range("duty_step", self.duty_step, 1e-4, 0.1)?;
        if self.measure_periods == 0 {
            return Err(Invalid::new("measure_periods", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// What is known of the plant before identification, and how identified values become the
/// controller's parameter set Ωγ.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorConfig {
    /// Nominal (datasheet) effective chamber volume, mL; γ4 = R·T·kv/(SP·V).
    pub volume_ml: f64,
    /// Air temperature assumed by the model, K.
    pub temperature_k: f64,
    /// Datasheet effective orifice areas Cf·Av of the two valves, m².
    pub charge_cf_av_m2: f64,
    pub exhaust_cf_av_m2: f64,
    /// Multiplicative bounds of γ4 around its nominal value (V is uncertain).
    pub gamma4_scale: [f64; 2],
    /// A-priori bounds of the dead zone udz (SPEC §3 table).
    pub udz_bounds: [f64; 2],
    /// `[min, nominal, max]` of a0, a1, b0 before identification (SPEC §3 table).
    pub a0: [f64; 3],
    pub a1: [f64; 3],
    pub b0: [f64; 3],
    /// Segments of each data set identified separately to widen the parameter bounds.
    pub bound_windows: usize,
}

impl Validate for PriorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("volume_ml", self.volume_ml)?;
        positive("temperature_k", self.temperature_k)?;
        positive("charge_cf_av_m2", self.charge_cf_av_m2)?;
        positive("exhaust_cf_av_m2", self.exhaust_cf_av_m2)?;
        bounds_contain(
            "gamma4_scale",
            self.gamma4_scale[0],
            1.0,
            self.gamma4_scale[1],
        )?;
        positive("gamma4_scale[0]", self.gamma4_scale[0])?;
        in_range("udz_bounds[0]", self.udz_bounds[0], 0.0, 1.0)?;
        in_range("udz_bounds[1]", self.udz_bounds[1], self.udz_bounds[0], 1.0)?;
        for (name, v) in [("a0", self.a0), ("a1", self.a1), ("b0", self.b0)] {
            positive(&format!("{name}[0]"), v[0])?;
            bounds_contain(name, v[0], v[1], v[2])?;
        }
        if self.bound_windows > 64 {
            return Err(Invalid::new(
                "bound_windows",
                self.bound_windows,
                "must be at most 64",
            ));
        }
        Ok(())
    }
}

/// The comparison: seeds and which controller/trajectory pairs run.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComparisonConfig {
    /// Sensor-noise seeds the study repeats over (`--seeds` overrides).
    pub seeds: u32,
    /// Seed of the first repetition; repetition i uses `first_seed + i`.
    pub first_seed: u64,
    /// Leading part of every run excluded from the indexes, s (SPEC §8).
    pub skip_s: f64,
    pub trajectories: Vec<String>,
}

impl Validate for ComparisonConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if self.seeds == 0 {
            return Err(Invalid::new("seeds", 0, "must be at least 1"));
        }
        in_range("skip_s", self.skip_s, 0.0, 60.0)?;
        if self.trajectories.is_empty() {
            return Err(Invalid::new(
                "trajectories",
                "[]",
                "needs at least one trajectory",
            ));
        }
        Ok(())
    }
}

/// `config/study.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub timing: TimingConfig,
    /// Share of Data 1 used for estimation (the paper: the first 60 of 120 s).
    pub estimation_s: f64,
    pub data1: ExcitationConfig,
    pub data2: ExcitationConfig,
    pub valve_bench: ValveBenchConfig,
    pub prior: PriorConfig,
    pub comparison: ComparisonConfig,
    /// The sensor service's angular-rate estimator (SPEC §7.4: 2nd-order low-pass at ≈ 30 Hz).
    pub acquisition: RateEstimatorConfig,
    /// The valve driver's own safety limits (watchdog, pressure limit, command checks).
    pub valve_safety: SafetyConfig,
}

impl Validate for StudyConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.timing.validate().map_err(|e| e.within("timing"))?;
        self.data1.validate().map_err(|e| e.within("data1"))?;
        self.data2.validate().map_err(|e| e.within("data2"))?;
        in_range(
            "estimation_s",
            self.estimation_s,
            1.0,
            self.data1.duration_s - 1.0,
        )?;
        self.valve_bench
            .validate()
            .map_err(|e| e.within("valve_bench"))?;
        let per_period = self.timing.sample_hz / self.timing.carrier_hz;
        for (name, periods) in [
            (
                "valve_bench.settle_periods",
                self.valve_bench.settle_periods,
            ),
            (
                "valve_bench.measure_periods",
                self.valve_bench.measure_periods,
            ),
        ] {
            let windows = f64::from(periods) * per_period;
            if (windows - windows.round()).abs() > 1e-9 {
                return Err(Invalid::new(
                    name,
                    periods,
                    format!(
                        "must span a whole number of control samples ({per_period:.4} per carrier period)"
                    ),
                ));
            }
        }
        self.prior.validate().map_err(|e| e.within("prior"))?;
        self.comparison
            .validate()
            .map_err(|e| e.within("comparison"))?;
        self.acquisition
            .validate()
            .map_err(|e| e.within("acquisition"))
    }
}

/// Identification options file (`config/ident.toml`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentConfig {
    pub srivc: SrivcOptions,
    pub valve_fit: ValveFitOptions,
}

impl Validate for IdentConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.srivc.validate().map_err(|e| e.within("srivc"))?;
        self.valve_fit.validate().map_err(|e| e.within("valve_fit"))
    }
}

/// Every configuration file a command needs, loaded and validated together.
#[derive(Debug, Clone)]
pub struct ConfigSet {
    pub plant: PlantConfig,
    pub plant_path: PathBuf,
    pub control: ControlConfig,
    pub ident: IdentConfig,
    pub trajectories: TrajectorySet,
    pub study: StudyConfig,
}

impl ConfigSet {
    /// Load `plant.toml`, `control.toml`, `ident.toml`, `trajectories.toml` and `study.toml` from
    /// `dir`; `plant` replaces the plant file when given.
    pub fn load(dir: &Path, plant: Option<&Path>) -> Result<Self, ConfigError> {
        let plant_path = plant.map_or_else(|| dir.join("plant.toml"), Path::to_path_buf);
        let study: StudyConfig = frsba_config::load(&dir.join("study.toml"))?;
        let trajectories_path = dir.join("trajectories.toml");
        let trajectories = TrajectorySet::load(&trajectories_path)?;
        for (i, name) in study.comparison.trajectories.iter().enumerate() {
            if trajectories.get(name).is_none() {
                return Err(ConfigError::Invalid {
                    path: dir.join("study.toml"),
                    invalid: Invalid::new(
                        format!("comparison.trajectories[{i}]"),
                        name,
                        format!("no such trajectory in {}", trajectories_path.display()),
                    ),
                });
            }
        }
        Ok(Self {
            plant: frsba_config::load(&plant_path)?,
            plant_path,
            control: frsba_config::load(&dir.join("control.toml"))?,
            ident: frsba_config::load(&dir.join("ident.toml"))?,
            trajectories,
            study,
        })
    }
}

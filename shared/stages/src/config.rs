//! The study's own configuration (`config/study.toml`): timing, the identification protocol, the
//! valve bench, the a-priori model knowledge, and which runs make up the comparison.
//!
//! The plant, the sensors' data sheet, the controllers, the identification options and the
//! trajectories each have their own file; [`ConfigSet`] loads them all from one directory so
//! every command sees the same set.

use std::path::{Path, PathBuf};

use frsba_config::{ConfigError, Invalid, Validate, in_range};
use frsba_control::ControlConfig;
use frsba_ident::{PneumaticOptions, SrivcOptions, ValveFitOptions};
use frsba_plant::PlantConfig;
use frsba_rig::RigConfig;
use frsba_sensor::{RateEstimatorConfig, SensorSheet};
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

    /// The fewest control samples after which a sample falls on a carrier edge again, and the
    /// carrier periods they span (10 and 3 at 200 Hz and 60 Hz); `None` when no sample up to
    /// the 1000th does (the valve bench needs its runs to start on edges).
    pub fn edge_alignment(&self) -> Option<(u64, u64)> {
        (1..=1000u64).find_map(|n| {
            let periods = n as f64 * self.carrier_hz / self.sample_hz;
            let whole = periods.round();
            ((periods - whole).abs() < 1e-9 && whole >= 1.0).then_some((n, whole as u64))
        })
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

/// The valve bench (paper Fig. 4, docs/model.md §2.5) on the rig, through its sensors: for each
/// valve, each start pressure and each duty of the grid, one run (`frsba_control::BenchRun`):
/// the chamber brought to the start pressure on/off and held, then the valve at the duty.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveBenchConfig {
    /// Start pressures of the runs, kPa gauge: the conditions of Eq. 8's fit.
    pub conditions_kpa: Vec<f64>,
    /// Duty grid step (0.01 → 101 runs from 0 to 1 per valve and condition).
    pub duty_step: f64,
    /// Both valves closed this long once the start pressure is reached, s (the actuator
    /// settles; the run then starts on the next carrier edge).
    pub hold_s: f64,
    /// A run ends on the first whole block of carrier periods (at least two) after the
    /// measured pressure moved this far from its start, kPa ...
    pub span_kpa: f64,
    /// ... or after this many carrier periods (whole blocks of the sample/carrier alignment:
    /// a multiple of 3 at 200/60 Hz).
    pub measure_periods: u32,
    /// The reach phase gives up after this long, s (the run is then an error).
    pub reach_timeout_s: f64,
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
            let field = format!("conditions_kpa[{i}]");
            in_range(&field, *p, 0.0, 240.0)?;
            // The exhaust valve is measured too: it passes nothing from a chamber at the
            // atmosphere's pressure, and its curve could not be fitted.
            if *p <= 0.0 {
                return Err(Invalid::new(
                    field,
                    p,
                    "must be > 0 kPa gauge: the exhaust valve passes no air from a chamber at \
                     atmospheric pressure",
                ));
            }
        }
        in_range("duty_step", self.duty_step, 1e-4, 0.1)?;
        in_range("hold_s", self.hold_s, 0.0, 60.0)?;
        in_range("span_kpa", self.span_kpa, 0.1, 100.0)?;
        in_range("reach_timeout_s", self.reach_timeout_s, 0.01, 600.0)?;
        if self.measure_periods == 0 {
            return Err(Invalid::new("measure_periods", 0, "must be at least 1"));
        }
        Ok(())
    }
}

/// What the lab knows before identification — facts of its bench, not of the actuator — and
/// how identified values become the controller's parameter set Ωγ. Everything the model needs
/// of the actuator, the valves and the chamber is measured (the valve bench, Data 1/Data 2);
/// the a-priori model the pressure loop runs on for Data 1/Data 2 is the bench's.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorConfig {
    /// Temperature of the air, K: the one the flow shape φ of Eq. 6 is evaluated at, on the
    /// bench and in the controller (a wrong value moves the identified κ, not κ·φ).
    pub temperature_k: f64,
    /// Segments of each data set identified separately to widen the parameter bounds.
    pub bound_windows: usize,
}

impl Validate for PriorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("temperature_k", self.temperature_k, 200.0, 400.0)?;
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

/// Where Data 1 and Data 2's multi-sines are placed in pressure (`[excitation_placement]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlacementMode {
    /// From the measured static map: the pressures of the comparison trajectories' angle
    /// range widened by `margin_deg` on each side.
    Measured,
    /// `[data1.signal]` and `[data2.signal]` `min`/`max` as written (a lab pins the range).
    Fixed,
}

/// How the identification's excitation is placed over the actuator's pressures: measured from
/// the reachability staircase's static map, or fixed by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementConfig {
    pub mode: PlacementMode,
    /// Measured: the angle added below the trajectories' smallest angle and above their
    /// largest before the map is inverted, deg.
    pub margin_deg: f64,
    /// Measured: the placed range stays this far below `valve_safety.pressure_limit_kpa`
    /// (and at or above 0 kPa gauge), kPa.
    pub headroom_kpa: f64,
}

impl Default for PlacementConfig {
    /// A study.toml written before the placement existed keeps its fixed range.
    fn default() -> Self {
        Self {
            mode: PlacementMode::Fixed,
            margin_deg: 2.0,
            headroom_kpa: 10.0,
        }
    }
}

impl Validate for PlacementConfig {
    fn validate(&self) -> Result<(), Invalid> {
        in_range("margin_deg", self.margin_deg, 0.0, 45.0)?;
        if !(self.headroom_kpa.is_finite() && self.headroom_kpa > 0.0) {
            return Err(Invalid::new(
                "headroom_kpa",
                self.headroom_kpa,
                "must be a finite number > 0 kPa: the multi-sine must stay below the valve \
                 driver's pressure limit",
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
    /// Where Data 1 and Data 2 lie in pressure: measured from the static map, or their own
    /// `min`/`max` (the default of a file without the section).
    #[serde(default)]
    pub excitation_placement: PlacementConfig,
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
        // A multi-sine resolves its lines only over whole periods: on less than one the lowest
        // line is not even a cycle, and the estimate's interval grows past zero.
        let period_s = 1.0 / self.data1.signal.f0_hz;
        if self.estimation_s < period_s {
            return Err(Invalid::new(
                "estimation_s",
                self.estimation_s,
                format!(
                    "must span at least one period of Data 1's multi-sine, 1/data1.signal.f0_hz \
                     = {period_s} s"
                ),
            ));
        }
        self.valve_safety
            .validate()
            .map_err(|e| e.within("valve_safety"))?;
        for (name, data) in [("data1", &self.data1), ("data2", &self.data2)] {
            let signal = &data.signal;
            // The chamber exhausts to the atmosphere: it cannot go below 0 kPa gauge.
            if signal.min < 0.0 {
                return Err(Invalid::new(
                    format!("{name}.signal.min"),
                    signal.min,
                    "must be >= 0 kPa gauge: the chamber exhausts to the atmosphere and cannot \
                     be brought below it",
                ));
            }
            let limit = self.valve_safety.pressure_limit_kpa;
            if signal.max >= limit {
                return Err(Invalid::new(
                    format!("{name}.signal.max"),
                    signal.max,
                    format!(
                        "must be below valve_safety.pressure_limit_kpa = {limit}: the valve \
                         driver closes the charging valve there, so the multi-sine could not be \
                         tracked"
                    ),
                ));
            }
        }
        self.excitation_placement
            .validate()
            .map_err(|e| e.within("excitation_placement"))?;
        let limit = self.valve_safety.pressure_limit_kpa;
        let headroom = self.excitation_placement.headroom_kpa;
        if headroom >= limit {
            return Err(Invalid::new(
                "excitation_placement.headroom_kpa",
                headroom,
                format!(
                    "must be below valve_safety.pressure_limit_kpa = {limit}: the placed \
                     multi-sine's ceiling is the limit less the headroom"
                ),
            ));
        }
        self.valve_bench
            .validate()
            .map_err(|e| e.within("valve_bench"))?;
        // The bench's runs start on a carrier edge and last whole blocks of the alignment.
        let Some((_, block_periods)) = self.timing.edge_alignment() else {
            return Err(Invalid::new(
                "timing.carrier_hz",
                self.timing.carrier_hz,
                format!(
                    "with sample_hz = {} no control sample up to the 1000th falls on a carrier \
                     edge again: the valve bench's runs must start on edges",
                    self.timing.sample_hz
                ),
            ));
        };
        let periods = u64::from(self.valve_bench.measure_periods);
        if periods % block_periods != 0 || periods < 2 * block_periods {
            return Err(Invalid::new(
                "valve_bench.measure_periods",
                periods,
                format!(
                    "must be a whole number of blocks of {block_periods} carrier periods (a \
                     sample falls on an edge every {block_periods}), at least two"
                ),
            ));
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
    /// The valves' lumped gain κ from the bench (files written before it read the default).
    #[serde(default)]
    pub pneumatic: PneumaticOptions,
}

impl Validate for IdentConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.srivc.validate().map_err(|e| e.within("srivc"))?;
        self.valve_fit
            .validate()
            .map_err(|e| e.within("valve_fit"))?;
        self.pneumatic.validate().map_err(|e| e.within("pneumatic"))
    }
}

/// The sensors' data sheet's file name in a configuration directory.
pub const SENSORS_FILE: &str = "sensors.toml";

/// Every configuration file a command needs, loaded and validated together.
#[derive(Debug, Clone)]
pub struct ConfigSet {
    /// The simulated plant (`plant.toml`, or `--plant`): the hardware of the in-process rig and
    /// of the pipeline's plant-sim. Identification and control never read it; they see the
    /// plant only through a runner's experiments.
    pub plant: PlantConfig,
    pub plant_path: PathBuf,
    /// The sensors' data sheet (`sensors.toml`): acquisition's calibration, identification's
    /// latencies, and the devices the simulator's sensors follow.
    pub sensors: SensorSheet,
    pub control: ControlConfig,
    pub ident: IdentConfig,
    pub trajectories: TrajectorySet,
    pub study: StudyConfig,
    /// The rig (`--rig`, `config/rigs/*.toml`): which device backs each signal; the simulated
    /// rig unless a rig file is given.
    pub rig: RigConfig,
}

impl ConfigSet {
    /// Load `plant.toml`, `sensors.toml`, `control.toml`, `ident.toml`, `trajectories.toml` and
    /// `study.toml` from `dir`; `plant` replaces the plant file when given.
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
        let set = Self {
            plant: frsba_config::load(&plant_path)?,
            plant_path,
            sensors: frsba_config::load(&dir.join(SENSORS_FILE))?,
            control: frsba_config::load(&dir.join("control.toml"))?,
            ident: frsba_config::load(&dir.join("ident.toml"))?,
            trajectories,
            study,
            rig: RigConfig::simulated(),
        };
        set.check_across().map_err(|invalid| ConfigError::Invalid {
            path: dir.join("study.toml"),
            invalid,
        })?;
        Ok(set)
    }

    /// The same set on the rig of the file `path` (validated, and checked against the sensors'
    /// data sheet: an emulated board's ADC must be the pressure sensors' ADC).
    pub fn with_rig(mut self, path: &Path) -> Result<Self, ConfigError> {
        let rig = RigConfig::load(path)?;
        if let Some(why) = rig.unsupported() {
            return Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                invalid: Invalid::new("valves.backend", "(this combination)", why),
            });
        }
        if let Some(e) = &rig.emulator {
            for (name, sensor) in [
                ("chamber_pressure", &self.sensors.chamber_pressure),
                ("supply_pressure", &self.sensors.supply_pressure),
            ] {
                if u32::from(e.adc_bits) != sensor.bits {
                    return Err(ConfigError::Invalid {
                        path: path.to_path_buf(),
                        invalid: Invalid::new(
                            "emulator.adc_bits",
                            e.adc_bits,
                            format!(
                                "must be the pressure sensors' ADC resolution: {SENSORS_FILE} \
                                 {name}.bits = {}",
                                sensor.bits
                            ),
                        ),
                    });
                }
            }
        }
        self.rig = rig;
        Ok(self)
    }

    /// The rules between `study.toml` and the other files, each of which is valid alone; the
    /// field named is study.toml's, the reason names the other file's setting. Without them the
    /// study stops later with an error about something else (a record "too short", a plant
    /// valve that "passes no air").
    fn check_across(&self) -> Result<(), Invalid> {
        let study = &self.study;
        let srivc = &self.ident.srivc;
        let ts = study.timing.sample_time_s();
        let needed = frsba_ident::min_record_samples(srivc, ts);
        let have = crate::io::sample_count(study.estimation_s, study.timing.sample_hz);
        if have < needed {
            return Err(Invalid::new(
                "estimation_s",
                study.estimation_s,
                format!(
                    "must hold at least {needed} samples ({} s) for the identification: \
                     ident.toml srivc.discard_s = {} s of warm-up, then two Newey–West lag \
                     windows of srivc.nw_lag_s = {} s (and at least 40 samples)",
                    needed as f64 * ts,
                    srivc.discard_s,
                    srivc.nw_lag_s
                ),
            ));
        }
        let supply = &self.plant.supply;
        let lowest_supply_kpa = supply.pressure_kpa - supply.ripple_kpa.abs();
        for (i, p) in study.valve_bench.conditions_kpa.iter().enumerate() {
            if *p >= lowest_supply_kpa {
                return Err(Invalid::new(
                    format!("valve_bench.conditions_kpa[{i}]"),
                    p,
                    format!(
                        "must be below the supply pressure of {}, supply.pressure_kpa − \
                         ripple_kpa = {lowest_supply_kpa} kPa: the charging valve passes no air \
                         into a chamber at or above it",
                        self.plant_path.display()
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // Tests panic on failure by design.
    use super::*;

    fn repo() -> ConfigSet {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        ConfigSet::load(&dir, None).unwrap()
    }

    /// A rig file replaces the simulated rig; an emulated board whose ADC is not the pressure
    /// sensors' is refused by name, before anything runs.
    #[test]
    fn a_rig_file_is_loaded_and_checked_against_the_sensors() {
        let rigs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/rigs");
        assert!(repo().rig.is_simulated());
        let hil = repo().with_rig(&rigs.join("hil.toml")).unwrap();
        assert!(hil.rig.emulator.is_some());
        let mut ten_bits = repo();
        ten_bits.sensors.chamber_pressure.bits = 10;
        match ten_bits.with_rig(&rigs.join("hil.toml")).unwrap_err() {
            ConfigError::Invalid { path, invalid } => {
                assert!(path.ends_with("hil.toml"));
                assert_eq!(
                    (invalid.field.as_str(), invalid.value.as_str()),
                    ("emulator.adc_bits", "14")
                );
                assert!(
                    invalid.reason.contains("chamber_pressure.bits = 10"),
                    "{}",
                    invalid.reason
                );
            }
            e => panic!("{e}"),
        }
    }

    /// Each value below passes its own field's check but stopped the study later with an
    /// error about something else (a model bound, a record "too short", a plant valve).
    #[test]
    fn values_that_cannot_work_are_rejected_by_name() {
        let check = |edit: &dyn Fn(&mut ConfigSet), field: &str, reason: &str| {
            let mut set = repo();
            edit(&mut set);
            let err = set
                .study
                .validate()
                .and_then(|()| set.check_across())
                .unwrap_err();
            assert_eq!(err.field, field, "{err}");
            assert!(err.reason.contains(reason), "`{reason}` not in: {err}");
        };
        check(
            &|s| {
                s.study.data1.signal.f0_hz = 0.5;
                s.study.estimation_s = 2.5;
            },
            "estimation_s",
            "ident.toml srivc.discard_s = 2 s",
        );
        check(
            &|s| s.ident.srivc.nw_lag_s = 40.0,
            "estimation_s",
            "srivc.nw_lag_s = 40 s",
        );
        check(
            &|s| s.study.data1.signal.f0_hz = 0.01,
            "estimation_s",
            "1/data1.signal.f0_hz = 100 s",
        );
        check(
            &|s| s.study.excitation_placement.headroom_kpa = 150.0,
            "excitation_placement.headroom_kpa",
            "valve_safety.pressure_limit_kpa = 150",
        );
        check(
            &|s| s.study.excitation_placement.headroom_kpa = 0.0,
            "excitation_placement.headroom_kpa",
            "> 0 kPa",
        );
        check(
            &|s| s.study.excitation_placement.margin_deg = -1.0,
            "excitation_placement.margin_deg",
            "[0, 45]",
        );
        check(
            &|s| s.study.data1.signal.min = -20.0,
            "data1.signal.min",
            "atmosphere",
        );
        check(
            &|s| s.study.data2.signal.max = 150.0,
            "data2.signal.max",
            "valve_safety.pressure_limit_kpa = 150",
        );
        check(
            &|s| s.study.valve_bench.conditions_kpa[0] = 0.0,
            "valve_bench.conditions_kpa[0]",
            "exhaust valve",
        );
        check(
            &|s| s.plant.supply.pressure_kpa = 80.0,
            "valve_bench.conditions_kpa[4]",
            "ripple_kpa = 79 kPa",
        );
    }

    #[test]
    fn the_repositorys_values_and_the_edges_that_work_pass() {
        let mut set = repo();
        set.study.validate().unwrap();
        set.check_across().unwrap();
        // One period of Data 1's multi-sine is enough (f0 = 0.05 Hz: 20 s).
        set.study.estimation_s = 20.0;
        set.study.data1.signal.min = 0.0;
        set.study.validate().unwrap();
        set.check_across().unwrap();
    }
}

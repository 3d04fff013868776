//! Reference trajectories T1–T4 (SPEC §6), built from `config/trajectories.toml`.
//!
//! The ARC law (SPEC §7) differentiates the desired pressure, which contains θ̈d, so it needs
//! θd, θ̇d, θ̈d and θd⁽³⁾: every trajectory is smooth to the third derivative and [`sample`]
//! returns all four analytically.
//!
//! - **steps**: constant levels joined by the 7th-order polynomial
//!   s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷, τ = (t − at_s)/transition_s ∈ [0, 1]: the lowest-order
//!   polynomial whose first three derivatives vanish at both ends, so θd is C³ and has no
//!   overshoot. A step's transition *starts* at its `at_s`.
//! - **sine**: `shape = "sine"` is offset + A·sin(2πft); `shape = "cosine"` is offset − A·cos(2πft),
//!   which starts at rest at its lowest value (T3: 35 − 20·cos(πt) starts at 15°).
//! - **multisine**: a [`Multisine`] designed at load time with its own phase seed. With
//!   `start_at_minimum` (default) time is shifted so that the trajectory starts at `min_deg`, at
//!   rest, like T3 — the plant can then start in equilibrium.
//!
//! Outside `[0, duration_s]` the formulas continue (steps hold their levels; sine and multi-sine
//! keep going); a run decides how long to track.
//!
//! **Validation** checks internal consistency (increasing step times, transitions that end
//! before the next step and before `duration_s`, …) and that the whole trajectory stays inside
//! `angle_range_deg`: step levels are the exact range of a steps trajectory (the polynomial is
//! monotone), the sine's range over `[0, duration_s]` is computed exactly, a multi-sine spans
//! exactly `[min_deg, max_deg]` over a period. Errors name the dotted field, e.g.
//! `T1.steps[1].to_deg`, and its value.
//!
//! [`sample`]: Trajectory::sample

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, TAU};
use std::fmt;
use std::path::Path;

use frsba_config::{ConfigError, Invalid, Validate, finite, non_negative, positive};
use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::SignalError;
use crate::multisine::{
    Multisine, MultisineSpec, default_clip_alpha, default_f0_hz, default_iterations,
    default_restarts, default_sample_hz,
};

/// The reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrajectorySample {
    /// θd, deg.
    pub angle_deg: f64,
    /// θ̇d, deg/s.
    pub rate_dps: f64,
    /// θ̈d, deg/s².
    pub accel_dps2: f64,
    /// θd⁽³⁾, deg/s³.
    pub jerk_dps3: f64,
}

// ---------------------------------------------------------------------------------------------
// Config

/// One step of a steps trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepConfig {
    /// Start of the transition, s.
    pub at_s: f64,
    /// Level reached at `at_s + transition_s`, deg.
    pub to_deg: f64,
}

/// Point-to-point trajectory (T1, T2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepsConfig {
    /// Level before the first step, deg.
    pub initial_deg: f64,
    /// Steps in increasing time.
    pub steps: Vec<StepConfig>,
    /// Duration of each smooth transition, s.
    pub transition_s: f64,
    /// Length of a run, s.
    pub duration_s: f64,
}

/// Which trigonometric function a sine trajectory follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SineShape {
    /// offset + A·sin(2πft): starts at the offset, moving up.
    Sine,
    /// offset − A·cos(2πft): starts at rest at offset − A.
    Cosine,
}

/// Sinusoidal trajectory (T3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineConfig {
    pub offset_deg: f64,
    pub amplitude_deg: f64,
    pub frequency_hz: f64,
    pub shape: SineShape,
    /// Length of a run, s.
    pub duration_s: f64,
}

fn default_true() -> bool {
    true
}

/// Multi-sine trajectory (T4): the fields of a [`MultisineSpec`] in degrees, plus its length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultisineTrajectoryConfig {
    /// Band `[lo, hi]`, Hz.
    pub band_hz: [f64; 2],
    /// Lowest angle over a period, deg.
    pub min_deg: f64,
    /// Highest angle over a period, deg.
    pub max_deg: f64,
    /// Length of a run, s.
    pub duration_s: f64,
    /// Seed of the phase search (keep it different from the identification signal's).
    pub seed: u64,
    #[serde(default = "default_f0_hz")]
    pub f0_hz: f64,
    #[serde(default = "default_sample_hz")]
    pub sample_hz: f64,
    #[serde(default = "default_clip_alpha")]
    pub clip_alpha: f64,
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    #[serde(default = "default_restarts")]
    pub restarts: usize,
    /// Shift time so that the trajectory starts at `min_deg`, at rest.
    #[serde(default = "default_true")]
    pub start_at_minimum: bool,
}

impl MultisineTrajectoryConfig {
    /// The design this trajectory asks for.
    pub fn spec(&self) -> MultisineSpec {
        MultisineSpec {
            f0_hz: self.f0_hz,
            band_hz: self.band_hz,
            min: self.min_deg,
            max: self.max_deg,
            sample_hz: self.sample_hz,
            clip_alpha: self.clip_alpha,
            iterations: self.iterations,
            restarts: self.restarts,
            seed: self.seed,
        }
    }
}

/// One trajectory table, tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum TrajectoryConfig {
    Steps(StepsConfig),
    Sine(SineConfig),
    Multisine(MultisineTrajectoryConfig),
}

impl TrajectoryConfig {
    /// Length of a run, s.
    pub fn duration_s(&self) -> f64 {
        match self {
            Self::Steps(c) => c.duration_s,
            Self::Sine(c) => c.duration_s,
            Self::Multisine(c) => c.duration_s,
        }
    }

    /// Check that the whole trajectory stays inside `range_deg` (call after `validate`).
    pub fn check_range(&self, range_deg: [f64; 2]) -> Result<(), Invalid> {
        let [lo, hi] = range_deg;
        let inside = |v: f64| (lo..=hi).contains(&v);
        let leaves = format!("leaves angle_range_deg [{lo}, {hi}]");
        match self {
            Self::Steps(c) => {
                if !inside(c.initial_deg) {
                    return Err(Invalid::new("initial_deg", c.initial_deg, leaves));
                }
                for (i, step) in c.steps.iter().enumerate() {
                    if !inside(step.to_deg) {
                        return Err(Invalid::new(
                            format!("steps[{i}].to_deg"),
                            step.to_deg,
                            leaves,
                        ));
                    }
                }
            }
            Self::Sine(c) => {
                if !inside(c.offset_deg) {
                    return Err(Invalid::new("offset_deg", c.offset_deg, leaves));
                }
                let [min, max] = sine_range_deg(c);
                if !(inside(min) && inside(max)) {
                    return Err(Invalid::new(
                        "amplitude_deg",
                        c.amplitude_deg,
                        format!("the trajectory spans [{min}, {max}] deg and {leaves}"),
                    ));
                }
            }
            Self::Multisine(c) => {
                if !inside(c.min_deg) {
                    return Err(Invalid::new("min_deg", c.min_deg, leaves));
                }
                if !inside(c.max_deg) {
                    return Err(Invalid::new("max_deg", c.max_deg, leaves));
                }
            }
        }
        Ok(())
    }
}

impl Validate for StepsConfig {
    fn validate(&self) -> Result<(), Invalid> {
        finite("initial_deg", self.initial_deg)?;
        positive("transition_s", self.transition_s)?;
        positive("duration_s", self.duration_s)?;
        for (i, step) in self.steps.iter().enumerate() {
            let at = format!("steps[{i}].at_s");
            non_negative(&at, step.at_s)?;
            finite(&format!("steps[{i}].to_deg"), step.to_deg)?;
            if i > 0 {
                let previous = self.steps[i - 1].at_s;
                if step.at_s <= previous {
                    return Err(Invalid::new(
                        at,
                        step.at_s,
                        format!(
                            "step times must increase (steps[{}].at_s = {previous})",
                            i - 1
                        ),
                    ));
                }
                if step.at_s - previous < self.transition_s {
                    return Err(Invalid::new(
                        "transition_s",
                        self.transition_s,
                        format!(
                            "longer than the {} s between steps[{}] and steps[{i}]",
                            step.at_s - previous,
                            i - 1
                        ),
                    ));
                }
            }
        }
        if let Some(last) = self.steps.last()
            && last.at_s + self.transition_s > self.duration_s
        {
            return Err(Invalid::new(
                format!("steps[{}].at_s", self.steps.len() - 1),
                last.at_s,
                format!(
                    "its transition (transition_s = {}) must end by duration_s = {}",
                    self.transition_s, self.duration_s
                ),
            ));
        }
        Ok(())
    }
}

impl Validate for SineConfig {
    fn validate(&self) -> Result<(), Invalid> {
        finite("offset_deg", self.offset_deg)?;
        non_negative("amplitude_deg", self.amplitude_deg)?;
        positive("frequency_hz", self.frequency_hz)?;
        positive("duration_s", self.duration_s)
    }
}

impl Validate for MultisineTrajectoryConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("duration_s", self.duration_s)?;
        finite("min_deg", self.min_deg)?;
        finite("max_deg", self.max_deg)?;
        if self.max_deg <= self.min_deg {
            return Err(Invalid::new(
                "max_deg",
                self.max_deg,
                format!("must be greater than min_deg ({})", self.min_deg),
            ));
        }
        // The remaining fields carry the spec's names.
        self.spec().validate()
    }
}

impl Validate for TrajectoryConfig {
    fn validate(&self) -> Result<(), Invalid> {
        match self {
            Self::Steps(c) => c.validate(),
            Self::Sine(c) => c.validate(),
            Self::Multisine(c) => c.validate(),
        }
    }
}

/// `config/trajectories.toml`: `angle_range_deg` and one table per trajectory, keyed by name.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajectoryFile {
    /// Every trajectory must stay inside `[lo, hi]`, deg.
    pub angle_range_deg: [f64; 2],
    /// The trajectory tables, by name (sorted).
    #[serde(flatten)]
    pub trajectories: BTreeMap<String, TrajectoryConfig>,
}

// Hand-written so that every other top-level key is read as a trajectory table straight from the
// TOML deserializer (serde's `flatten` would buffer them and lose the error positions, and does
// not combine with `deny_unknown_fields`). A misspelt top-level scalar therefore fails to parse as
// a trajectory table, with its line.
impl<'de> Deserialize<'de> for TrajectoryFile {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct FileVisitor;
        impl<'de> Visitor<'de> for FileVisitor {
            type Value = TrajectoryFile;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("`angle_range_deg` and one table per trajectory")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut angle_range_deg = None;
                let mut trajectories = BTreeMap::new();
                while let Some(key) = map.next_key::<String>()? {
                    if key == "angle_range_deg" {
                        if angle_range_deg.is_some() {
                            return Err(de::Error::duplicate_field("angle_range_deg"));
                        }
                        angle_range_deg = Some(map.next_value()?);
                    } else {
                        let config = map.next_value_seed(TableSeed(&key))?;
                        if trajectories.insert(key.clone(), config).is_some() {
                            return Err(de::Error::custom(format!("duplicate trajectory `{key}`")));
                        }
                    }
                }
                Ok(TrajectoryFile {
                    angle_range_deg: angle_range_deg
                        .ok_or_else(|| de::Error::missing_field("angle_range_deg"))?,
                    trajectories,
                })
            }
        }
        deserializer.deserialize_map(FileVisitor)
    }
}

/// Reads one top-level value as a trajectory table, so that a misspelt scalar key is reported
/// as "expected a trajectory table" rather than as a confusing enum error.
struct TableSeed<'a>(&'a str);

impl<'de> de::DeserializeSeed<'de> for TableSeed<'_> {
    type Value = TrajectoryConfig;
    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for TableSeed<'_> {
    type Value = TrajectoryConfig;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}` to be a trajectory table with a `kind` (the only other top-level key is \
             `angle_range_deg`)",
            self.0
        )
    }
    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
        TrajectoryConfig::deserialize(de::value::MapAccessDeserializer::new(map))
    }
}

impl Validate for TrajectoryFile {
    fn validate(&self) -> Result<(), Invalid> {
        let [lo, hi] = self.angle_range_deg;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Invalid::new(
                "angle_range_deg",
                format!("[{lo}, {hi}]"),
                "must be finite with lo < hi",
            ));
        }
        let mut seen: BTreeMap<String, &str> = BTreeMap::new();
        for (name, config) in &self.trajectories {
            if name.trim().is_empty() {
                return Err(Invalid::new(
                    format!("\"{name}\""),
                    "(table)",
                    "a trajectory needs a non-empty name",
                ));
            }
            if let Some(other) = seen.insert(name.to_lowercase(), name) {
                return Err(Invalid::new(
                    name.as_str(),
                    "(table)",
                    format!("clashes with `{other}`: trajectory names are case-insensitive"),
                ));
            }
            config.validate().map_err(|e| e.within(name))?;
            config
                .check_range(self.angle_range_deg)
                .map_err(|e| e.within(name))?;
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Runtime

/// One step, precomputed for sampling.
#[derive(Debug, Clone, Copy)]
struct Step {
    at_s: f64,
    from_deg: f64,
    delta_deg: f64,
}

#[derive(Debug, Clone)]
enum Shape {
    Steps {
        initial_deg: f64,
        steps: Vec<Step>,
        transition_s: f64,
    },
    Sine {
        offset_deg: f64,
        amplitude_deg: f64,
        omega_rad_s: f64,
        phase_rad: f64,
        period_s: f64,
    },
    Multisine {
        signal: Box<Multisine>,
        time_shift_s: f64,
    },
}

/// A reference trajectory, ready to sample.
#[derive(Debug, Clone)]
pub struct Trajectory {
    name: String,
    duration_s: f64,
    shape: Shape,
}

impl Trajectory {
    /// Build a trajectory from its config (validated here; the range check needs the file's
    /// `angle_range_deg` and is done by [`TrajectorySet`]). A multi-sine is designed now.
    pub fn from_config(name: &str, config: &TrajectoryConfig) -> Result<Self, SignalError> {
        config.validate().map_err(|e| e.within(name))?;
        let shape = match config {
            TrajectoryConfig::Steps(c) => {
                let mut level = c.initial_deg;
                let steps = c
                    .steps
                    .iter()
                    .map(|s| {
                        let step = Step {
                            at_s: s.at_s,
                            from_deg: level,
                            delta_deg: s.to_deg - level,
                        };
                        level = s.to_deg;
                        step
                    })
                    .collect();
                Shape::Steps {
                    initial_deg: c.initial_deg,
                    steps,
                    transition_s: c.transition_s,
                }
            }
            TrajectoryConfig::Sine(c) => Shape::Sine {
                offset_deg: c.offset_deg,
                amplitude_deg: c.amplitude_deg,
                omega_rad_s: TAU * c.frequency_hz,
                phase_rad: sine_phase_rad(c.shape),
                period_s: 1.0 / c.frequency_hz,
            },
            TrajectoryConfig::Multisine(c) => {
                let signal = Multisine::design(&c.spec()).map_err(|e| match e {
                    SignalError::Invalid(invalid) => SignalError::Invalid(invalid.within(name)),
                    other => other,
                })?;
                let time_shift_s = if c.start_at_minimum {
                    signal.time_of_min_s()
                } else {
                    0.0
                };
                Shape::Multisine {
                    signal: Box::new(signal),
                    time_shift_s,
                }
            }
        };
        Ok(Self {
            name: name.to_string(),
            duration_s: config.duration_s(),
            shape,
        })
    }

    /// The reference at `t_s` (O(1) for sine, O(log steps) for steps, O(lines) for multi-sine;
    /// no allocation).
    #[inline]
    pub fn sample(&self, t_s: f64) -> TrajectorySample {
        match &self.shape {
            Shape::Steps {
                initial_deg,
                steps,
                transition_s,
            } => {
                let i = steps.partition_point(|s| s.at_s <= t_s);
                if i == 0 {
                    return hold(*initial_deg);
                }
                let step = steps[i - 1];
                let tau = (t_s - step.at_s) / transition_s;
                if tau >= 1.0 {
                    return hold(step.from_deg + step.delta_deg);
                }
                let [s, s1, s2, s3] = smooth_step(tau);
                let k1 = step.delta_deg / transition_s;
                let k2 = k1 / transition_s;
                TrajectorySample {
                    angle_deg: step.from_deg + step.delta_deg * s,
                    rate_dps: k1 * s1,
                    accel_dps2: k2 * s2,
                    jerk_dps3: k2 / transition_s * s3,
                }
            }
            Shape::Sine {
                offset_deg,
                amplitude_deg,
                omega_rad_s,
                phase_rad,
                period_s,
            } => {
                let w = *omega_rad_s;
                let (s, c) = (w * t_s.rem_euclid(*period_s) + phase_rad).sin_cos();
                let a = *amplitude_deg;
                TrajectorySample {
                    angle_deg: offset_deg + a * s,
                    rate_dps: a * w * c,
                    accel_dps2: -a * w * w * s,
                    jerk_dps3: -a * w * w * w * c,
                }
            }
            Shape::Multisine {
                signal,
                time_shift_s,
            } => {
                let [angle_deg, rate_dps, accel_dps2, jerk_dps3] =
                    signal.derivatives(t_s + time_shift_s);
                TrajectorySample {
                    angle_deg,
                    rate_dps,
                    accel_dps2,
                    jerk_dps3,
                }
            }
        }
    }

    /// θd is constant at `t_s` and the last transition has ended (steps only; always false for
    /// sine and multi-sine). A transition occupies `[at_s, at_s + transition_s)`.
    #[inline]
    pub fn is_quasi_steady(&self, t_s: f64) -> bool {
        match &self.shape {
            Shape::Steps {
                steps,
                transition_s,
                ..
            } => {
                let i = steps.partition_point(|s| s.at_s <= t_s);
                i == 0 || (t_s - steps[i - 1].at_s) / transition_s >= 1.0
            }
            Shape::Sine { .. } | Shape::Multisine { .. } => false,
        }
    }

    /// Length of a run, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The table name in the file (e.g. `T1`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// `steps`, `sine` or `multisine`.
    pub fn kind(&self) -> &'static str {
        match self.shape {
            Shape::Steps { .. } => "steps",
            Shape::Sine { .. } => "sine",
            Shape::Multisine { .. } => "multisine",
        }
    }

    /// The designed signal of a multi-sine trajectory.
    pub fn multisine(&self) -> Option<&Multisine> {
        match &self.shape {
            Shape::Multisine { signal, .. } => Some(signal),
            _ => None,
        }
    }
}

fn hold(angle_deg: f64) -> TrajectorySample {
    TrajectorySample {
        angle_deg,
        ..TrajectorySample::default()
    }
}

/// s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ and its first three derivatives in τ, factored:
/// s′ = 140 τ³(1−τ)³, s″ = 420 τ²(1−τ)²(1−2τ), s‴ = 840 q((1−2τ)² − q) with q = τ(1−τ).
#[inline]
fn smooth_step(tau: f64) -> [f64; 4] {
    let t2 = tau * tau;
    let s = t2 * t2 * (35.0 + tau * (-84.0 + tau * (70.0 - 20.0 * tau)));
    let q = tau * (1.0 - tau);
    let r = 1.0 - 2.0 * tau;
    [
        s,
        140.0 * q * q * q,
        420.0 * q * q * r,
        840.0 * q * (r * r - q),
    ]
}

/// Phase ψ so that the sine trajectory is offset + A·sin(ωt + ψ).
fn sine_phase_rad(shape: SineShape) -> f64 {
    match shape {
        SineShape::Sine => 0.0,
        // −cos(x) = sin(x − π/2)
        SineShape::Cosine => -FRAC_PI_2,
    }
}

/// Exact range of a sine trajectory over `[0, duration_s]`.
fn sine_range_deg(c: &SineConfig) -> [f64; 2] {
    let p0 = sine_phase_rad(c.shape);
    let p1 = p0 + TAU * c.frequency_hz * c.duration_s;
    // sin reaches +1 at π/2 + 2πn and −1 at −π/2 + 2πn.
    let reaches = |peak: f64| {
        let n = ((p0 - peak) / TAU).ceil();
        peak + TAU * n <= p1
    };
    let (s0, s1) = (p0.sin(), p1.sin());
    let hi = if reaches(FRAC_PI_2) { 1.0 } else { s0.max(s1) };
    let lo = if reaches(-FRAC_PI_2) {
        -1.0
    } else {
        s0.min(s1)
    };
    [
        c.offset_deg + c.amplitude_deg * lo,
        c.offset_deg + c.amplitude_deg * hi,
    ]
}

/// All trajectories of a file, validated and built, sorted by name.
#[derive(Debug, Clone)]
pub struct TrajectorySet {
    angle_range_deg: [f64; 2],
    trajectories: Vec<Trajectory>,
}

impl TrajectorySet {
    /// Read, parse, validate and build `config/trajectories.toml` (designs T4's multi-sine).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file: TrajectoryFile = frsba_config::load(path)?;
        Self::build(&file, path)
    }

    /// As [`load`](Self::load), from TOML text; `path` only names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let file: TrajectoryFile = frsba_config::from_str(text, path)?;
        Self::build(&file, path)
    }

    /// Validate and build an already parsed file.
    pub fn from_file(file: &TrajectoryFile) -> Result<Self, SignalError> {
        file.validate()?;
        let trajectories = file
            .trajectories
            .iter()
            .map(|(name, config)| Trajectory::from_config(name, config))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            angle_range_deg: file.angle_range_deg,
            trajectories,
        })
    }

    fn build(file: &TrajectoryFile, path: &Path) -> Result<Self, ConfigError> {
        Self::from_file(file).map_err(|e| match e {
            SignalError::Invalid(invalid) => ConfigError::Invalid {
                path: path.to_path_buf(),
                invalid,
            },
            SignalError::Config(config) => config,
        })
    }

    /// The trajectory called `name`, case-insensitively (`"t3"` finds `T3`).
    pub fn get(&self, name: &str) -> Option<&Trajectory> {
        let wanted = name.to_lowercase();
        self.trajectories
            .iter()
            .find(|t| t.name.to_lowercase() == wanted)
    }

    /// Names in sorted order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.trajectories.iter().map(Trajectory::name)
    }

    /// Trajectories in name order.
    pub fn iter(&self) -> impl Iterator<Item = &Trajectory> {
        self.trajectories.iter()
    }

    pub fn len(&self) -> usize {
        self.trajectories.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    /// The admissible angle range every trajectory was checked against, deg.
    pub fn angle_range_deg(&self) -> [f64; 2] {
        self.angle_range_deg
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;
    use std::sync::OnceLock;

    use super::*;

    fn config_path() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/trajectories.toml")
    }

    /// The project's trajectory file, loaded once (T4's design takes a moment).
    fn project_set() -> &'static TrajectorySet {
        static SET: OnceLock<TrajectorySet> = OnceLock::new();
        SET.get_or_init(|| TrajectorySet::load(&config_path()).unwrap())
    }

    const STEPS_AND_SINE: &str = r#"
angle_range_deg = [0.0, 90.0]

[T1]
kind = "steps"
initial_deg = 20.0
steps = [{ at_s = 2.0, to_deg = 40.0 }, { at_s = 8.0, to_deg = 60.0 }]
transition_s = 0.5
duration_s = 15.0

[S]
kind = "sine"
offset_deg = 45.0
amplitude_deg = 10.0
frequency_hz = 0.7
shape = "sine"
duration_s = 15.0

[T3]
kind = "sine"
offset_deg = 35.0
amplitude_deg = 20.0
frequency_hz = 0.5
shape = "cosine"
duration_s = 15.0
"#;

    fn parse(text: &str) -> Result<TrajectorySet, ConfigError> {
        TrajectorySet::from_toml_str(text, Path::new("trajectories.toml"))
    }

    fn invalid(text: &str) -> Invalid {
        match parse(text) {
            Err(ConfigError::Invalid { invalid, .. }) => invalid,
            other => panic!("expected a validation error, got {other:?}"),
        }
    }

    /// Central differences of the sample's lower derivative against the analytic higher one.
    fn check_derivatives(t: &Trajectory, times: impl Iterator<Item = f64>) {
        let h = 1e-5;
        for time in times {
            let (p, m, s) = (t.sample(time + h), t.sample(time - h), t.sample(time));
            let pairs = [
                (p.angle_deg, m.angle_deg, s.rate_dps),
                (p.rate_dps, m.rate_dps, s.accel_dps2),
                (p.accel_dps2, m.accel_dps2, s.jerk_dps3),
            ];
            for (order, (up, down, analytic)) in pairs.into_iter().enumerate() {
                let fd = (up - down) / (2.0 * h);
                let tol = 1e-4 * (1.0 + analytic.abs());
                assert!(
                    (fd - analytic).abs() < tol,
                    "{} derivative {} at t = {time}: fd {fd} vs {analytic}",
                    t.name(),
                    order + 1
                );
            }
        }
    }

    #[test]
    fn project_file_defines_t1_to_t4() {
        let set = project_set();
        let names: Vec<&str> = set.names().collect();
        assert_eq!(names, ["T1", "T2", "T3", "T4"]);
        let durations: Vec<f64> = set.iter().map(Trajectory::duration_s).collect();
        assert_eq!(durations, [15.0, 17.0, 15.0, 20.0]);
        assert_eq!(set.angle_range_deg(), [0.0, 90.0]);
        assert_eq!(set.get("t3").unwrap().name(), "T3");
        assert_eq!(set.get("T4").unwrap().kind(), "multisine");
        assert!(set.get("T5").is_none());
        // T2's levels.
        let t2 = set.get("T2").unwrap();
        for (time, level) in [(1.0, 20.0), (5.0, 35.0), (10.0, 50.0), (16.0, 65.0)] {
            assert_eq!(t2.sample(time).angle_deg, level);
        }
    }

    #[test]
    fn steps_match_hand_computed_values() {
        let set = parse(STEPS_AND_SINE).unwrap();
        let t1 = set.get("T1").unwrap();
        assert_eq!(t1.sample(0.0), hold(20.0));
        assert_eq!(t1.sample(1.99), hold(20.0));
        assert_eq!(t1.sample(5.0), hold(40.0));
        assert_eq!(t1.sample(14.0), hold(60.0));
        // Mid-transition, τ = 0.5: s = 0.5, s′ = 140/64, s″ = 0, s‴ = 840·¼·(0 − ¼) = −52.5.
        let mid = t1.sample(2.25);
        assert!((mid.angle_deg - 30.0).abs() < 1e-12);
        assert!((mid.rate_dps - 20.0 * 140.0 / 64.0 / 0.5).abs() < 1e-9);
        assert!(mid.accel_dps2.abs() < 1e-9);
        assert!((mid.jerk_dps3 - 20.0 * -52.5 / 0.125).abs() < 1e-9);
        // τ = 0.25: s = 35/256 − 84/1024 + 70/4096 − 20/16384 = 0.070556640625
        let quarter = t1.sample(8.125);
        assert!((quarter.angle_deg - (40.0 + 20.0 * 0.070_556_640_625)).abs() < 1e-12);
        // The expanded polynomial agrees with the factored derivatives.
        for i in 0..=100 {
            let tau = i as f64 / 100.0;
            let [s, s1, s2, s3] = smooth_step(tau);
            let p =
                |c: &[f64], e: &[i32]| c.iter().zip(e).map(|(c, e)| c * tau.powi(*e)).sum::<f64>();
            assert!((s - p(&[35.0, -84.0, 70.0, -20.0], &[4, 5, 6, 7])).abs() < 1e-12);
            assert!((s1 - p(&[140.0, -420.0, 420.0, -140.0], &[3, 4, 5, 6])).abs() < 1e-11);
            assert!((s2 - p(&[420.0, -1680.0, 2100.0, -840.0], &[2, 3, 4, 5])).abs() < 1e-10);
            assert!((s3 - p(&[840.0, -5040.0, 8400.0, -4200.0], &[1, 2, 3, 4])).abs() < 1e-9);
        }
    }

    #[test]
    fn derivatives_match_finite_differences_for_every_kind() {
        let set = parse(STEPS_AND_SINE).unwrap();
        for t in set.iter() {
            check_derivatives(t, (0..3000).map(|i| 0.0037 + i as f64 * 0.005));
        }
        for t in project_set().iter() {
            check_derivatives(t, (0..4000).map(|i| 0.0037 + i as f64 * 0.005));
        }
    }

    #[test]
    fn steps_are_continuous_to_the_third_derivative_at_transition_ends() {
        for t in project_set().iter().filter(|t| t.kind() == "steps") {
            let Shape::Steps {
                steps,
                transition_s,
                ..
            } = &t.shape
            else {
                unreachable!()
            };
            for step in steps {
                for edge in [step.at_s, step.at_s + transition_s] {
                    // The jerk grows like 840·Δ/T⁴·ε from the edges: 2.7e-7 deg/s³ here.
                    let eps = 1e-12;
                    let (a, b) = (t.sample(edge - eps), t.sample(edge + eps));
                    for (x, y, what) in [
                        (a.angle_deg, b.angle_deg, "angle"),
                        (a.rate_dps, b.rate_dps, "rate"),
                        (a.accel_dps2, b.accel_dps2, "accel"),
                        (a.jerk_dps3, b.jerk_dps3, "jerk"),
                    ] {
                        assert!(
                            (x - y).abs() < 1e-5,
                            "{} {what} jumps at {edge}: {x} vs {y}",
                            t.name()
                        );
                    }
                    // And they all vanish there.
                    assert!(b.rate_dps.abs() < 1e-9 && b.accel_dps2.abs() < 1e-6);
                    assert!(b.jerk_dps3.abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn t3_starts_at_15_deg_at_rest_and_t4_at_its_minimum() {
        let t3 = project_set().get("T3").unwrap();
        let s = t3.sample(0.0);
        assert!((s.angle_deg - 15.0).abs() < 1e-12);
        assert!(s.rate_dps.abs() < 1e-12);
        // θ̈ = 20π² at the trough; 35° at a quarter period with rate 20π.
        assert!((s.accel_dps2 - 20.0 * PI_SQ).abs() < 1e-9);
        let q = t3.sample(0.5);
        assert!((q.angle_deg - 35.0).abs() < 1e-9);
        assert!((q.rate_dps - 20.0 * std::f64::consts::PI).abs() < 1e-9);
        assert!((t3.sample(1.0).angle_deg - 55.0).abs() < 1e-9);

        let t4 = project_set().get("T4").unwrap();
        let s = t4.sample(0.0);
        assert!((s.angle_deg - 15.0).abs() < 1e-9, "{}", s.angle_deg);
        assert!(s.rate_dps.abs() < 1e-6, "{}", s.rate_dps);
        let (lo, hi) = (0..20_000)
            .map(|i| t4.sample(i as f64 * 1e-3).angle_deg)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                (l.min(v), h.max(v))
            });
        assert!(lo >= 15.0 - 1e-9 && hi <= 60.0 + 1e-9, "[{lo}, {hi}]");
        assert!(hi > 59.99, "{hi}");
        let m = t4.multisine().unwrap();
        assert_eq!(m.line_count(), 10);
        assert!(m.rpf() <= 1.08);
    }

    const PI_SQ: f64 = std::f64::consts::PI * std::f64::consts::PI;

    #[test]
    fn sine_shape_starts_at_offset_moving_up() {
        let set = parse(STEPS_AND_SINE).unwrap();
        let s = set.get("S").unwrap();
        let at0 = s.sample(0.0);
        assert!((at0.angle_deg - 45.0).abs() < 1e-12);
        assert!((at0.rate_dps - 10.0 * TAU * 0.7).abs() < 1e-9);
        assert!(!s.is_quasi_steady(3.0));
    }

    #[test]
    fn quasi_steady_only_on_constant_levels() {
        let t1 = project_set().get("T1").unwrap();
        for (time, expected) in [
            (0.0, true),
            (1.99, true),
            (2.0, false),
            (2.49, false),
            (2.5, true),
            (7.99, true),
            (8.2, false),
            (8.5, true),
            (14.9, true),
        ] {
            assert_eq!(t1.is_quasi_steady(time), expected, "t = {time}");
        }
        for name in ["T3", "T4"] {
            let t = project_set().get(name).unwrap();
            assert!(
                (0..3000).all(|i| !t.is_quasi_steady(i as f64 * 0.005)),
                "{name}"
            );
        }
    }

    #[test]
    fn range_validation_names_field_and_value() {
        let text = STEPS_AND_SINE.replace("to_deg = 60.0", "to_deg = 95.0");
        let err = invalid(&text);
        assert_eq!(err.field, "T1.steps[1].to_deg");
        assert_eq!(err.value, "95");
        assert!(
            err.reason.contains("angle_range_deg [0, 90]"),
            "{}",
            err.reason
        );

        let text = STEPS_AND_SINE.replace("initial_deg = 20.0", "initial_deg = -5.0");
        assert_eq!(invalid(&text).field, "T1.initial_deg");

        // T3 with 40° amplitude spans [−5, 75].
        let text = STEPS_AND_SINE.replace("amplitude_deg = 20.0", "amplitude_deg = 40.0");
        let err = invalid(&text);
        assert_eq!(
            (err.field.as_str(), err.value.as_str()),
            ("T3.amplitude_deg", "40")
        );
        assert!(err.reason.contains("[-5, 75]"), "{}", err.reason);

        // The exact sine range: 0.2 s of 45 + 50·sin(2π·0.5·t) peaks at 45 + 50·sin(0.2π) ≈ 74.4,
        // inside the range, although offset + amplitude = 95 is not.
        let short = STEPS_AND_SINE
            .replace("amplitude_deg = 10.0", "amplitude_deg = 50.0")
            .replace("frequency_hz = 0.7", "frequency_hz = 0.5")
            .replacen("duration_s = 15.0\n\n[T3]", "duration_s = 0.2\n\n[T3]", 1);
        assert!(parse(&short).is_ok());

        let t4 = r#"
angle_range_deg = [0.0, 90.0]
[T4]
kind = "multisine"
band_hz = [0.0, 0.5]
min_deg = 15.0
max_deg = 95.0
duration_s = 20.0
seed = 4
"#;
        let err = invalid(t4);
        assert_eq!(
            (err.field.as_str(), err.value.as_str()),
            ("T4.max_deg", "95")
        );
        // The message names the file too.
        let msg = parse(t4).unwrap_err().to_string();
        assert!(
            msg.starts_with("trajectories.toml: field `T4.max_deg` = 95"),
            "{msg}"
        );
    }

    #[test]
    fn consistency_validation() {
        let swapped = STEPS_AND_SINE.replace("at_s = 8.0", "at_s = 1.5");
        let err = invalid(&swapped);
        assert_eq!(
            (err.field.as_str(), err.value.as_str()),
            ("T1.steps[1].at_s", "1.5")
        );

        let crowded = STEPS_AND_SINE.replace("at_s = 8.0", "at_s = 2.3");
        let err = invalid(&crowded);
        assert_eq!(
            (err.field.as_str(), err.value.as_str()),
            ("T1.transition_s", "0.5")
        );

        let late = STEPS_AND_SINE.replace("at_s = 8.0", "at_s = 14.8");
        assert_eq!(invalid(&late).field, "T1.steps[1].at_s");

        let negative = STEPS_AND_SINE.replace("transition_s = 0.5", "transition_s = 0.0");
        assert_eq!(invalid(&negative).field, "T1.transition_s");

        let no_freq = STEPS_AND_SINE.replace("frequency_hz = 0.5", "frequency_hz = -0.5");
        assert_eq!(invalid(&no_freq).field, "T3.frequency_hz");

        let bad_range = STEPS_AND_SINE.replace("[0.0, 90.0]", "[90.0, 0.0]");
        assert_eq!(invalid(&bad_range).field, "angle_range_deg");

        let clash = format!(
            "{STEPS_AND_SINE}\n[t1]\nkind = \"sine\"\noffset_deg = 30.0\namplitude_deg = 1.0\nfrequency_hz = 1.0\nshape = \"sine\"\nduration_s = 5.0\n"
        );
        let err = invalid(&clash);
        assert!(err.reason.contains("case-insensitive"), "{err}");

        let ms = r#"
angle_range_deg = [0.0, 90.0]
[T4]
kind = "multisine"
band_hz = [0.0, 0.5]
min_deg = 15.0
max_deg = 60.0
duration_s = 20.0
seed = 4
sample_hz = 201.33
"#;
        assert_eq!(invalid(ms).field, "T4.sample_hz");
    }

    #[test]
    fn parse_errors_name_the_line() {
        let typo = STEPS_AND_SINE.replace(
            "transition_s = 0.5",
            "transition_s = 0.5\ntransiton_s = 1.0",
        );
        let msg = parse(&typo).unwrap_err().to_string();
        assert!(msg.contains("transiton_s"), "{msg}");

        let kind = STEPS_AND_SINE.replace(
            "kind = \"sine\"\noffset_deg = 45.0",
            "kind = \"ramp\"\noffset_deg = 45.0",
        );
        let msg = parse(&kind).unwrap_err().to_string();
        assert!(msg.contains("ramp"), "{msg}");

        let missing = STEPS_AND_SINE.replace("angle_range_deg = [0.0, 90.0]", "");
        let msg = parse(&missing).unwrap_err().to_string();
        assert!(msg.contains("angle_range_deg"), "{msg}");

        // A misspelt top-level key is read as a trajectory table and rejected with its line.
        let scalar = STEPS_AND_SINE.replace(
            "angle_range_deg",
            "angle_range_deg = [0.0, 90.0]\nangle_rnge_deg",
        );
        let err = parse(&scalar).unwrap_err();
        assert!(matches!(err, ConfigError::Parse { line: 3, .. }), "{err}");
    }

    #[test]
    fn from_config_validates_and_serialization_round_trips() {
        let bad = TrajectoryConfig::Sine(SineConfig {
            offset_deg: 30.0,
            amplitude_deg: -1.0,
            frequency_hz: 1.0,
            shape: SineShape::Sine,
            duration_s: 5.0,
        });
        match Trajectory::from_config("X", &bad) {
            Err(SignalError::Invalid(e)) => assert_eq!(e.field, "X.amplitude_deg"),
            other => panic!("{other:?}"),
        }
        let file: TrajectoryFile = toml::from_str(STEPS_AND_SINE).unwrap();
        let text = toml::to_string(&file).unwrap();
        let back: TrajectoryFile = toml::from_str(&text).unwrap();
        assert_eq!(back, file);
    }
}

//! Controllers: ARC, SMC and PID, working-mode selection, the inner pressure loop, relay
//! auto-tuning (SPEC §7, §4 protocol, §7.6).
//!
//! Every algorithm here is a pure step core: `step(&mut self, input) -> output`, no I/O, no
//! clock reads (time arrives in [`ControlInput::time_s`]), no allocation per step. The same core
//! runs in the unit tests of this crate (against the averaged-model testbed in `testbed.rs`), in
//! the in-process closed loop of `frsba-study`, and behind the IPC services.
//!
//! Modules:
//! - [`arc`] — the two-step backstepping adaptive robust controller (ARC) and its Γ = 0 variant
//!   (SMC), with the math in pure functions so the partial derivatives can be tested;
//! - [`adaptation`] — what keeps ARC's γ̂ from drifting besides the projection (dead zone,
//!   σ/e-modification, excitation gate: `[arc.drift]`);
//! - [`mode`] — working-mode selection (charge / exhaust / hold), SPEC §7.5, two rules;
//! - [`pressure_loop`] — step 2 alone, tracking a given desired pressure (identification);
//! - [`bench`] — one run of the valve bench: reach a pressure on/off, hold, fixed duty;
//! - [`pid`] — the signed-duty PID of the paper's comparison (C1);
//! - [`relay`] — Åström–Hägglund relay auto-tuning and the PID tuning rules;
//! - [`projection`] — the discontinuous projection of the adaptation law (Eqs. 12–13);
//! - [`valve`] — the valve flow term f of Eq. 10 (from the bench's κ) and the minimum-pulse rule
//!   (§2.4);
//! - [`model`] — [`ControllerModel`], what the controller knows of the plant;
//! - [`config`] — [`ControlConfig`], the whole `config/control.toml`.
//!
//! Units: angle deg, rate deg/s, pressure kPa gauge, duty 0..=1, the valves' flow term f in
//! kPa/s (their full-open pressure rate, [`valve`]), time s.
#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod adaptation;
pub mod arc;
pub mod bench;
pub mod config;
pub mod mode;
pub mod model;
pub mod pid;
pub mod pressure_loop;
pub mod projection;
pub mod relay;
pub mod valve;

#[cfg(test)]
mod testbed;

pub use adaptation::DriftConfig;
pub use arc::{Arc, ArcConfig, DesiredPressure, DutyLaw, desired_pressure, duty_law};
pub use bench::{BenchRun, BenchRunConfig};
pub use config::ControlConfig;
pub use mode::{ModeConfig, ModeInput, ModeSelector, RateRule, TableRule};
pub use model::ControllerModel;
pub use pid::{Pid, PidBaseConfig, PidConfig, PidGains, PidRefinement, PidRefinementConfig};
pub use pressure_loop::{PressureLoop, PressureLoopConfig};
pub use projection::{proj, project};
pub use relay::{RelayConfig, RelayResult, RelayTuner, refine, tyreus_luyben, ziegler_nichols};

use frsba_config::Invalid;

/// Working mode of the two valves (SPEC §7.5): which valve is driven by PWM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Mode {
    /// Charging valve PWM, exhaust valve closed.
    Charge = 1,
    /// Exhaust valve PWM, charging valve closed.
    Exhaust = 2,
    /// Both valves closed.
    Hold = 3,
}

impl Mode {
    /// The paper's mode number (1, 2, 3).
    #[inline]
    pub fn as_u8(self) -> u8 {
        self as u8
    }

    /// Index into `ControlOutput::duty` of the valve this mode drives (`None` for Hold).
    #[inline]
    pub fn valve_index(self) -> Option<usize> {
        match self {
            Mode::Charge => Some(0),
            Mode::Exhaust => Some(1),
            Mode::Hold => None,
        }
    }
}

/// The desired trajectory at one sample: θd and its first three derivatives (ARC needs all of
/// them: Ṗvd contains θd⁽³⁾).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    pub angle_deg: f64,
    pub rate_dps: f64,
    pub accel_dps2: f64,
    pub jerk_dps3: f64,
}

/// What a controller receives each sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlInput {
    /// Sample time, s (from the acquisition, never from a clock read here).
    pub time_s: f64,
    /// Measured bending angle, deg.
    pub angle_deg: f64,
    /// Angular-rate estimate from the sensor service, deg/s.
    pub rate_dps: f64,
    /// Measured chamber pressure, kPa gauge.
    pub pressure_kpa: f64,
    /// Measured supply pressure, kPa gauge.
    pub supply_kpa: f64,
    /// The desired trajectory at `time_s`.
    pub reference: Reference,
}

/// What a controller commands each sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Duty of [charging valve, exhaust valve], each in 0..=1; the inactive valve is 0.
    pub duty: [f64; 2],
    /// The working mode chosen this sample.
    pub mode: Mode,
    /// Desired chamber pressure Pvd, kPa gauge (0 for controllers without one: PID, relay).
    pub desired_pressure_kpa: f64,
    /// Step-1 sliding variable S1 = ė + KS1·e, deg/s (0 where not defined).
    pub s1: f64,
    /// Pressure discrepancy S2 = Pv − Pvd, kPa (0 where not defined).
    pub s2: f64,
    /// Parameter estimate γ̂ used for this sample (units of [`ControllerModel::gamma_nominal`];
    /// zeros for PID and relay).
    pub gamma_hat: [f64; 5],
}

impl ControlOutput {
    /// Both valves closed, nothing else known: the defined safe output.
    pub const HOLD: ControlOutput = ControlOutput {
        duty: [0.0, 0.0],
        mode: Mode::Hold,
        desired_pressure_kpa: 0.0,
        s1: 0.0,
        s2: 0.0,
        gamma_hat: [0.0; 5],
    };
}

/// A closed-loop angle controller: one pure step per sample.
pub trait Controller {
    /// Compute the valve duties for this sample.
    fn step(&mut self, input: &ControlInput) -> ControlOutput;
    /// Short name for logs and tables ("ARC", "SMC", "PID").
    fn name(&self) -> &'static str;
}

/// Why a controller could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("invalid controller configuration: {0}")]
    Config(Invalid),
    #[error("invalid controller model: {0}")]
    Model(Invalid),
    #[error("sample time {0} s must be a finite number > 0")]
    SampleTime(f64),
}

pub(crate) fn check_sample_time(sample_time_s: f64) -> Result<(), ControlError> {
    if sample_time_s.is_finite() && sample_time_s > 0.0 {
        Ok(())
    } else {
        Err(ControlError::SampleTime(sample_time_s))
    }
}

/// Map a signed duty (u > 0 → charging valve, u < 0 → exhaust valve, 0 → both closed) to the
/// valves, as the PID and the relay command them (SPEC §7.6 C1).
pub fn signed_duty_output(u: f64) -> ControlOutput {
    let mut out = ControlOutput::HOLD;
    if u > 0.0 {
        out.duty = [u.min(1.0), 0.0];
        out.mode = Mode::Charge;
    } else if u < 0.0 {
        out.duty = [0.0, (-u).min(1.0)];
        out.mode = Mode::Exhaust;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_numbers_are_the_papers() {
        assert_eq!(Mode::Charge.as_u8(), 1);
        assert_eq!(Mode::Exhaust.as_u8(), 2);
        assert_eq!(Mode::Hold.as_u8(), 3);
        assert_eq!(Mode::Charge.valve_index(), Some(0));
        assert_eq!(Mode::Exhaust.valve_index(), Some(1));
        assert_eq!(Mode::Hold.valve_index(), None);
    }

    #[test]
    fn signed_duty_drives_one_valve() {
        let c = signed_duty_output(0.3);
        assert_eq!((c.duty, c.mode), ([0.3, 0.0], Mode::Charge));
        let e = signed_duty_output(-0.4);
        assert_eq!((e.duty, e.mode), ([0.0, 0.4], Mode::Exhaust));
        let h = signed_duty_output(0.0);
        assert_eq!((h.duty, h.mode), ([0.0, 0.0], Mode::Hold));
        assert_eq!(signed_duty_output(1.7).duty, [1.0, 0.0]);
        assert_eq!(signed_duty_output(f64::NAN).mode, Mode::Hold);
    }
}

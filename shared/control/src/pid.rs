//! The PID of the paper's comparison (SPEC §7.6 C1): relay auto-tuned, then refined.
//!
//! One signed duty u drives both valves: u > 0 opens the charging valve with duty u, u < 0 the
//! exhaust valve with duty |u|, u = 0 closes both (Hold).
//!
//! **Units.** The gains are in percent of duty, as the paper and the relay test report them:
//! `kp` in %/deg, `ki` in %/(deg·s), `kd` in %·s/deg (so the reference ZN gains read Kp 12,
//! Ki 59, Kd 0.61). Every other duty quantity — `deadzone_compensation`, `deadband`,
//! `integral_limit`, `output_limit` and the output — is a fraction 0..=1.
//!
//! Design, with the reasons:
//! - **Derivative on measurement** (no kick on the setpoint steps of T1/T2): D = −kd·θ̇f, where
//!   θ̇f is the sensor service's rate estimate `rate_dps` through a first-order low-pass at
//!   `derivative_lowpass_hz` (40 Hz by default), discretized exactly: α = 1 − exp(−2π·fc·Ts).
//!   The filter starts at the first measured rate, so there is no start-up transient.
//! - **Dead-zone compensation**: the valves do not flow below u_min ≈ 0.18–0.2, so a nonzero
//!   command becomes u + c·sign(u), c = `deadzone_compensation`. sign(0) = 0: a zero command
//!   stays 0 (Hold).
//! - **Deadband**: a command with |u| ≤ `deadband` (default 0.01 duty) is 0. Without it the
//!   compensation turns a command dithering around 0 into ±c pulses on both valves every sample.
//! - **Anti-windup by conditional integration**: the integral is not advanced on a sample where
//!   the output saturates at ±`output_limit` *and* the error pushes further into that
//!   saturation; it is also clamped to ±`integral_limit` (duty).

use frsba_config::{Invalid, Validate, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::{
    ControlError, ControlInput, ControlOutput, Controller, check_sample_time, signed_duty_output,
};

/// PID gains: kp %/deg, ki %/(deg·s), kd %·s/deg.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

impl Validate for PidGains {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("kp", self.kp)?;
        non_negative("ki", self.ki)?;
        non_negative("kd", self.kd)
    }
}

/// Scale factors applied to relay-tuned gains (the paper's refinement).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidRefinement {
    pub kp_scale: f64,
    pub ki_scale: f64,
    pub kd_scale: f64,
}

impl Validate for PidRefinement {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("kp_scale", self.kp_scale)?;
        non_negative("ki_scale", self.ki_scale)?;
        non_negative("kd_scale", self.kd_scale)
    }
}

/// Refinements per trajectory group: `steps` for T1/T2, `tracking` for T3/T4.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidRefinementConfig {
    pub steps: PidRefinement,
    pub tracking: PidRefinement,
}

impl Default for PidRefinementConfig {
    /// SPEC §7.6 reference: T1/T2 Kp ×1.5, Ki ×2, Kd ×1; T3/T4 Kp ×1, Ki ×2, Kd ×1.
    fn default() -> Self {
        Self {
            steps: PidRefinement {
                kp_scale: 1.5,
                ki_scale: 2.0,
                kd_scale: 1.0,
            },
            tracking: PidRefinement {
                kp_scale: 1.0,
                ki_scale: 2.0,
                kd_scale: 1.0,
            },
        }
    }
}

impl Validate for PidRefinementConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.steps.validate().map_err(|e| e.within("steps"))?;
        self.tracking.validate().map_err(|e| e.within("tracking"))
    }
}

/// Everything of the PID but its gains (the `[pid]` table; the gains come from the relay test).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidBaseConfig {
    /// Cut-off of the low-pass on the measured rate, Hz.
    pub derivative_lowpass_hz: f64,
    /// Dead-zone compensation c of u + c·sign(u), duty.
    pub deadzone_compensation: f64,
    /// |u| at or below which the command is 0, duty.
    pub deadband: f64,
    /// Bound on |integral term|, duty.
    pub integral_limit: f64,
    /// Bound on |u|, duty.
    pub output_limit: f64,
    /// Relay-gain refinements per trajectory group.
    pub refinement: PidRefinementConfig,
}

impl Default for PidBaseConfig {
    /// SPEC §7.6: 40 Hz low-pass, compensation 0.2; ours: deadband 0.01, integral limit 0.5,
    /// output limit 1.
    fn default() -> Self {
        Self {
            derivative_lowpass_hz: 40.0,
            deadzone_compensation: 0.2,
            deadband: 0.01,
            integral_limit: 0.5,
            output_limit: 1.0,
            refinement: PidRefinementConfig::default(),
        }
    }
}

impl PidBaseConfig {
    /// The full PID configuration with these gains.
    pub fn with_gains(&self, gains: PidGains) -> PidConfig {
        PidConfig {
            kp: gains.kp,
            ki: gains.ki,
            kd: gains.kd,
            derivative_lowpass_hz: self.derivative_lowpass_hz,
            deadzone_compensation: self.deadzone_compensation,
            deadband: self.deadband,
            integral_limit: self.integral_limit,
            output_limit: self.output_limit,
        }
    }
}

impl Validate for PidBaseConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.with_gains(PidGains {
            kp: 0.0,
            ki: 0.0,
            kd: 0.0,
        })
        .validate()?;
        self.refinement
            .validate()
            .map_err(|e| e.within("refinement"))
    }
}

/// A complete PID configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// %/deg.
    pub kp: f64,
    /// %/(deg·s).
    pub ki: f64,
    /// %·s/deg.
    pub kd: f64,
    /// Hz.
    pub derivative_lowpass_hz: f64,
    /// Duty.
    pub deadzone_compensation: f64,
    /// Duty.
    pub deadband: f64,
    /// Duty.
    pub integral_limit: f64,
    /// Duty.
    pub output_limit: f64,
}

impl PidConfig {
    pub fn gains(&self) -> PidGains {
        PidGains {
            kp: self.kp,
            ki: self.ki,
            kd: self.kd,
        }
    }
}

impl Validate for PidConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.gains().validate()?;
        positive("derivative_lowpass_hz", self.derivative_lowpass_hz)?;
        in_range(
            "deadzone_compensation",
            self.deadzone_compensation,
            0.0,
            1.0,
        )?;
        in_range("deadband", self.deadband, 0.0, 1.0)?;
        non_negative("integral_limit", self.integral_limit)?;
        in_range("output_limit", self.output_limit, 0.0, 1.0)?;
        positive("output_limit", self.output_limit)
    }
}

/// The signed-duty PID.
#[derive(Debug, Clone)]
pub struct Pid {
    cfg: PidConfig,
    sample_time_s: f64,
    alpha: f64,
    integral: f64,
    rate_filtered_dps: f64,
    started: bool,
}

impl Pid {
    pub fn new(cfg: PidConfig, sample_time_s: f64) -> Result<Self, ControlError> {
        cfg.validate().map_err(ControlError::Config)?;
        check_sample_time(sample_time_s)?;
        let alpha =
            1.0 - (-2.0 * std::f64::consts::PI * cfg.derivative_lowpass_hz * sample_time_s).exp();
        Ok(Self {
            cfg,
            sample_time_s,
            alpha,
            integral: 0.0,
            rate_filtered_dps: 0.0,
            started: false,
        })
    }

    pub fn config(&self) -> &PidConfig {
        &self.cfg
    }

    /// The integral term, duty.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.rate_filtered_dps = 0.0;
        self.started = false;
    }

    fn compensate(&self, u: f64) -> f64 {
        if u.abs() <= self.cfg.deadband {
            0.0
        } else {
            u + self.cfg.deadzone_compensation * u.signum()
        }
    }

    /// The signed duty for this sample (before the mapping to the valves).
    pub fn signed_duty(&mut self, input: &ControlInput) -> f64 {
        let e = input.reference.angle_deg - input.angle_deg;
        if !(e.is_finite() && input.rate_dps.is_finite()) {
            return 0.0;
        }
        if self.started {
            self.rate_filtered_dps += self.alpha * (input.rate_dps - self.rate_filtered_dps);
        } else {
            self.rate_filtered_dps = input.rate_dps;
            self.started = true;
        }
        let cfg = &self.cfg;
        let p = cfg.kp * e / 100.0;
        let d = -cfg.kd * self.rate_filtered_dps / 100.0;
        let integrated = (self.integral + cfg.ki * e * self.sample_time_s / 100.0)
            .clamp(-cfg.integral_limit, cfg.integral_limit);
        let u = self.compensate(p + integrated + d);
        let winding_up = u.abs() > cfg.output_limit && u * e > 0.0;
        let u = if winding_up {
            self.compensate(p + self.integral + d)
        } else {
            self.integral = integrated;
            u
        };
        u.clamp(-cfg.output_limit, cfg.output_limit)
    }
}

impl Controller for Pid {
    fn step(&mut self, input: &ControlInput) -> ControlOutput {
        let u = self.signed_duty(input);
        signed_duty_output(u)
    }

    fn name(&self) -> &'static str {
        "PID"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Mode, Reference};

    fn input(angle: f64, rate: f64, setpoint: f64) -> ControlInput {
        ControlInput {
            angle_deg: angle,
            rate_dps: rate,
            reference: Reference {
                angle_deg: setpoint,
                ..Reference::default()
            },
            ..ControlInput::default()
        }
    }

    fn cfg(kp: f64, ki: f64, kd: f64) -> PidConfig {
        PidBaseConfig::default().with_gains(PidGains { kp, ki, kd })
    }

    #[test]
    fn proportional_with_deadzone_compensation() {
        let mut pid = Pid::new(cfg(12.0, 0.0, 0.0), 0.005).unwrap();
        // e = 2°: 12 %/deg · 2 = 24 % → 0.24 + 0.2 = 0.44 on the charging valve.
        let out = pid.step(&input(38.0, 0.0, 40.0));
        assert_eq!(out.mode, Mode::Charge);
        assert!((out.duty[0] - 0.44).abs() < 1e-12 && out.duty[1] == 0.0);
        // e = −1°: −0.12 − 0.2 → exhaust 0.32.
        let out = pid.step(&input(41.0, 0.0, 40.0));
        assert_eq!(out.mode, Mode::Exhaust);
        assert!((out.duty[1] - 0.32).abs() < 1e-12 && out.duty[0] == 0.0);
        // Inside the deadband (|u| = 0.006 ≤ 0.01): Hold.
        let out = pid.step(&input(40.0005, 0.0, 40.0));
        assert_eq!((out.mode, out.duty), (Mode::Hold, [0.0, 0.0]));
        // On the setpoint: sign(0) = 0, Hold.
        assert_eq!(pid.step(&input(40.0, 0.0, 40.0)).mode, Mode::Hold);
    }

    #[test]
    fn integral_accumulates_ki_e_ts() {
        let mut pid = Pid::new(cfg(0.0, 50.0, 0.0), 0.005).unwrap();
        for _ in 0..10 {
            pid.step(&input(39.0, 0.0, 40.0));
        }
        // 10 · 50 %/(deg·s) · 1° · 5 ms = 2.5 % = 0.025 duty.
        assert!((pid.integral() - 0.025).abs() < 1e-12);
        let out = pid.step(&input(40.0, 0.0, 40.0));
        assert!((out.duty[0] - (0.025 + 0.2)).abs() < 1e-12);
    }

    #[test]
    fn conditional_integration_stops_windup() {
        let mut c = cfg(100.0, 100.0, 0.0);
        c.integral_limit = 10.0; // let only conditional integration act
        let mut pid = Pid::new(c, 0.005).unwrap();
        // e = 5°: P alone is 5 duty → saturated; the integral must not move.
        for _ in 0..100 {
            let out = pid.step(&input(35.0, 0.0, 40.0));
            assert_eq!(out.duty, [1.0, 0.0]);
        }
        assert_eq!(pid.integral(), 0.0);
        // Small error, not saturated: it integrates again.
        pid.step(&input(39.9, 0.0, 40.0));
        assert!(pid.integral() > 0.0);
        // Saturated negative with a negative error: blocked as well.
        let before = pid.integral();
        let out = pid.step(&input(45.0, 0.0, 40.0));
        assert_eq!(out.duty, [0.0, 1.0]);
        assert_eq!(pid.integral(), before);
    }

    #[test]
    fn integral_limit_clamps() {
        let mut c = cfg(0.0, 1000.0, 0.0);
        c.integral_limit = 0.1;
        let mut pid = Pid::new(c, 0.005).unwrap();
        for _ in 0..100 {
            pid.step(&input(39.0, 0.0, 40.0));
        }
        assert!((pid.integral() - 0.1).abs() < 1e-15);
    }

    #[test]
    fn derivative_on_measurement_through_first_order_lowpass() {
        // kd = 1 %·s/deg, rate steps from 0 to 100 deg/s: after n samples the filtered rate is
        // 100(1 − (1 − α)^n), α = 1 − exp(−2π·40·0.005) = 0.715390.
        let mut c = cfg(0.0, 0.0, 1.0);
        c.deadzone_compensation = 0.0;
        c.deadband = 0.0;
        let mut pid = Pid::new(c, 0.005).unwrap();
        pid.step(&input(40.0, 0.0, 40.0));
        let alpha = 1.0 - (-2.0 * std::f64::consts::PI * 40.0 * 0.005f64).exp();
        assert!((alpha - 0.715_390).abs() < 1e-6);
        for n in 1..=5 {
            let u = pid.signed_duty(&input(40.0, 100.0, 40.0));
            let expected = -(100.0 * (1.0 - (1.0 - alpha).powi(n))) / 100.0;
            assert!((u - expected).abs() < 1e-12, "n = {n}: {u} vs {expected}");
        }
        // A setpoint step does not kick the derivative: the output is just P of the new error.
        // (Kp 1 %/deg, e = 20° → 0.2 + 0.2 compensation; a derivative on the error would add
        // kd·20°/5 ms = 200 duty.)
        let mut pid = Pid::new(cfg(1.0, 0.0, 5.0), 0.005).unwrap();
        pid.step(&input(20.0, 0.0, 20.0));
        let u = pid.signed_duty(&input(20.0, 0.0, 40.0));
        assert!((u - 0.4).abs() < 1e-12, "{u}");
    }

    #[test]
    fn non_finite_input_holds() {
        let mut pid = Pid::new(cfg(12.0, 59.0, 0.61), 0.005).unwrap();
        let out = pid.step(&input(f64::NAN, 0.0, 40.0));
        assert_eq!((out.mode, out.duty), (Mode::Hold, [0.0, 0.0]));
        assert_eq!(pid.integral(), 0.0);
    }

    #[test]
    fn validation_names_fields() {
        let mut c = cfg(12.0, 59.0, 0.61);
        c.derivative_lowpass_hz = 0.0;
        assert_eq!(c.validate().unwrap_err().field, "derivative_lowpass_hz");
        let mut b = PidBaseConfig::default();
        b.refinement.tracking.ki_scale = -1.0;
        assert_eq!(
            b.validate().unwrap_err().field,
            "refinement.tracking.ki_scale"
        );
    }
}

//! The inner pressure loop: step 2 of the controller alone (SPEC §4 protocol).
//!
//! Identification needs the chamber pressure to follow a multi-sine Pvd(t) while θ is logged;
//! the paper does it with the pressure part of its controller. Here S2 = Pv − Pvd with a known
//! Ṗvd, the mode comes from the rate rule with ρ = Ṗvd − K2·S2, and the duty is the step-2 law
//! ([`duty_law`]) with rate demand q = Ṗvd and φc = [0, 0, 0, f·uida, −f]: the same
//! compensation, feedback and robust terms as ARC, the same f clamping and minimum-pulse rule.
//! γ̂4, γ̂5 are the model's nominal values (no adaptation: the loop runs before the model is
//! known well). It needs only the valves' side of the model — γ4, γ5 with their bounds, the dead
//! zone, the minimum pulse, κ̂ ([`ControllerModel::validate_pneumatic`]) — which the valve bench
//! measures before the excitation: its γ1..γ3 are not read.

use frsba_config::{Invalid, Validate, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::arc::{StepTwoGains, duty_law};
use crate::mode::{ModeConfig, ModeInput, ModeSelector, RateRule};
use crate::model::ControllerModel;
use crate::valve::{clamp_flow, full_open_rate_kpa_s, min_pulse};
use crate::{ControlError, ControlOutput, Mode, check_sample_time};

/// Gains of the inner pressure loop (the `[pressure_loop]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureLoopConfig {
    /// K2 of uids1 = −K2·S2/(γ4min·f) and of ρ = Ṗvd − K2·S2, s⁻¹.
    pub k2: f64,
    /// ε2 of the robust term.
    pub eps2: f64,
    /// δ2 added to h2.
    pub delta2: f64,
    /// Lower bound on |f| wherever the law divides by it, kPa/s (f: the active valve's
    /// full-open pressure rate).
    pub f_min_kpa_s: f64,
    /// Apply the minimum-pulse rule.
    pub min_pulse: bool,
    /// Thresholds of the rate mode rule.
    pub mode: RateRule,
}

impl Default for PressureLoopConfig {
    /// K2 = 20 s⁻¹ (twice ARC's: the loop has no outer loop to lean on; chosen on the testbed,
    /// see the report in `testbed.rs`), ε2 = 1e5, δ2 = 1, f_min = 0.14 kPa/s, minimum pulse on,
    /// rate rule r_in = 2, r_out = 5 kPa/s, dwell 4.
    fn default() -> Self {
        Self {
            k2: 20.0,
            eps2: 1e5,
            delta2: 1.0,
            f_min_kpa_s: 0.14,
            min_pulse: true,
            mode: RateRule::default(),
        }
    }
}

impl Validate for PressureLoopConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("k2", self.k2)?;
        positive("eps2", self.eps2)?;
        non_negative("delta2", self.delta2)?;
        positive("f_min_kpa_s", self.f_min_kpa_s)?;
        self.mode.validate().map_err(|e| e.within("mode"))
    }
}

/// Step 2 tracking a given desired pressure.
#[derive(Debug, Clone)]
pub struct PressureLoop {
    cfg: PressureLoopConfig,
    model: ControllerModel,
    selector: ModeSelector,
    sample_time_s: f64,
}

impl PressureLoop {
    pub fn new(
        cfg: PressureLoopConfig,
        model: ControllerModel,
        sample_time_s: f64,
    ) -> Result<Self, ControlError> {
        cfg.validate().map_err(ControlError::Config)?;
        model.validate_pneumatic().map_err(ControlError::Model)?;
        check_sample_time(sample_time_s)?;
        Ok(Self {
            selector: ModeSelector::new(ModeConfig::Rate(cfg.mode)),
            cfg,
            model,
            sample_time_s,
        })
    }

    pub fn config(&self) -> &PressureLoopConfig {
        &self.cfg
    }

    /// The sample time the loop was built for, s (the law itself is static).
    pub fn sample_time_s(&self) -> f64 {
        self.sample_time_s
    }

    pub fn reset(&mut self) {
        self.selector.reset();
    }

    /// One sample: measured chamber and supply pressure (kPa gauge), desired pressure (kPa) and
    /// its rate (kPa/s). Non-finite inputs give Hold with both valves closed.
    pub fn step(
        &mut self,
        pressure_kpa: f64,
        supply_kpa: f64,
        desired_kpa: f64,
        desired_rate_kpa_s: f64,
    ) -> ControlOutput {
        let gamma_hat = self.model.gamma_nominal;
        let s2 = pressure_kpa - desired_kpa;
        let rho = desired_rate_kpa_s - self.cfg.k2 * s2;
        let finite = [pressure_kpa, supply_kpa, desired_kpa, desired_rate_kpa_s]
            .iter()
            .all(|v| v.is_finite());
        let mode = self.selector.step(&ModeInput {
            rho_kpa_s: if finite { rho } else { f64::NAN },
            ..ModeInput::default()
        });
        let mut out = ControlOutput {
            duty: [0.0, 0.0],
            mode,
            desired_pressure_kpa: desired_kpa,
            s1: 0.0,
            s2,
            gamma_hat,
        };
        let Some(valve) = mode.valve_index() else {
            return out;
        };
        let f = clamp_flow(
            full_open_rate_kpa_s(mode, pressure_kpa, supply_kpa, &self.model),
            mode,
            self.cfg.f_min_kpa_s,
        );
        let gains = StepTwoGains {
            k2: self.cfg.k2,
            eps2: self.cfg.eps2,
            delta2: self.cfg.delta2,
        };
        let law = duty_law(
            f,
            desired_rate_kpa_s,
            s2,
            [0.0; 3],
            &gamma_hat,
            &gains,
            &self.model,
        );
        let mut u = law.uid.clamp(0.0, 1.0);
        if self.cfg.min_pulse {
            u = min_pulse(u, self.model.udz, self.model.u_min);
        }
        if u.is_finite() {
            out.duty[valve] = u;
        } else {
            out.mode = Mode::Hold;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::{a_priori_model, gamma4_truth, kappa_truth};

    #[test]
    fn feed_forward_alone_gives_the_hand_computed_duty() {
        // S2 = 0, Ṗvd = 100 kPa/s charging from 250 kPa into 30 kPa gauge: choked, φ =
        // 0.0404184·351325/√293.15 = 829.37 kg/(s·m²), f = κ·φ = 0.490782·829.37 = 407.04 kPa/s
        // (the paper's 1.40223e6 kPa/kg × 2.9028e-4 kg/s), so
        // uid = udz + Ṗvd/(γ4 f) = 0.09 + 100/407.04 = 0.09 + 0.24568 = 0.33568.
        let m = a_priori_model();
        let mut pl = PressureLoop::new(PressureLoopConfig::default(), m, 0.005).unwrap();
        let out = pl.step(30.0, 250.0, 30.0, 100.0);
        assert_eq!(out.mode, Mode::Charge);
        let expected = 0.09 + 100.0 / (gamma4_truth() * kappa_truth() * 2.902_8e-4 / 3.5e-7);
        assert!(
            (out.duty[0] - expected).abs() < 1e-4,
            "{} vs {expected}",
            out.duty[0]
        );
        assert_eq!(out.duty[1], 0.0);
    }

    #[test]
    fn pressure_error_selects_the_valve_and_min_pulse_applies() {
        let m = a_priori_model();
        let mut pl = PressureLoop::new(PressureLoopConfig::default(), m.clone(), 0.005).unwrap();
        // 1 kPa too high, desired constant: ρ = −20 kPa/s → exhaust.
        let out = pl.step(51.0, 250.0, 50.0, 0.0);
        assert_eq!(out.mode, Mode::Exhaust);
        assert!(out.duty[1] >= m.u_min && out.duty[0] == 0.0);
        // Inside the band: stays exhausting (dwell), then holds once |ρ| < r_in.
        for _ in 0..3 {
            pl.step(50.0, 250.0, 50.0, 0.0);
        }
        let out = pl.step(50.0, 250.0, 50.0, 0.0);
        assert_eq!(out.mode, Mode::Hold);
        assert_eq!(out.duty, [0.0, 0.0]);
        // A fault closes both valves.
        let out = pl.step(f64::NAN, 250.0, 50.0, 0.0);
        assert_eq!((out.mode, out.duty), (Mode::Hold, [0.0, 0.0]));
    }
}

//! Relay auto-tuning (Åström–Hägglund) and the PID tuning rules (SPEC §7.6 C1).
//!
//! A relay with hysteresis around a setpoint makes the loop oscillate at its ultimate
//! frequency; from the oscillation's amplitude a and period Tu the describing function gives the
//! ultimate gain Ku = 4d/(π√(a² − εh²)) (d relay amplitude, εh relay hysteresis). The paper tunes
//! its PID this way, then refines the gains by hand per trajectory group.
//!
//! The tuner outputs a signed duty (bias ± d) mapped to the valves like the PID (u > 0 charging,
//! u < 0 exhaust). The relay goes high (charge) when the angle falls below setpoint − εh and low
//! when it rises above setpoint + εh. A cycle runs from one low→high switch to the next; its
//! period is the time between them and its amplitude half the angle's peak-to-peak within it.
//! The first `discard_cycles` cycles (the transient from rest) are dropped, the next
//! `measure_cycles` averaged; then [`RelayTuner::result`] is `Some` and the relay keeps
//! oscillating (the caller switches to the PID). If no result is reached within `timeout_s` of
//! the first sample, the tuner closes both valves and reports [`RelayTuner::timed_out`].
//!
//! Units: `amplitude` and `bias` are duty fractions; Ku is reported in %/deg (4·100·d/(π·…)),
//! the paper's unit and the PID's gain unit.

use frsba_config::{Invalid, Validate, finite, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::pid::{PidGains, PidRefinement};
use crate::{ControlInput, ControlOutput, signed_duty_output};

/// The relay experiment (the `[relay]` table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RelayConfig {
    /// Angle the relay oscillates around, deg.
    pub setpoint_deg: f64,
    /// Relay amplitude d, duty.
    pub amplitude: f64,
    /// Relay hysteresis εh, deg.
    pub hysteresis_deg: f64,
    /// Constant added to the relay output, duty (|bias| < amplitude).
    pub bias: f64,
    /// Cycles dropped as the transient.
    pub discard_cycles: u32,
    /// Cycles averaged (≥ 5).
    pub measure_cycles: u32,
    /// Give up (both valves closed) if no result after this long, s.
    pub timeout_s: f64,
}

impl Default for RelayConfig {
    /// SPEC §7.6: ±50 % around 40° with 0.5° hysteresis; ours: no bias, 2 transient cycles,
    /// 6 measured, 30 s timeout.
    fn default() -> Self {
        Self {
            setpoint_deg: 40.0,
            amplitude: 0.5,
            hysteresis_deg: 0.5,
            bias: 0.0,
            discard_cycles: 2,
            measure_cycles: 6,
            timeout_s: 30.0,
        }
    }
}

impl Validate for RelayConfig {
    fn validate(&self) -> Result<(), Invalid> {
        finite("setpoint_deg", self.setpoint_deg)?;
        in_range("amplitude", self.amplitude, 0.0, 1.0)?;
        positive("amplitude", self.amplitude)?;
        non_negative("hysteresis_deg", self.hysteresis_deg)?;
        finite("bias", self.bias)?;
        if self.bias.abs() >= self.amplitude {
            return Err(Invalid::new(
                "bias",
                self.bias,
                format!(
                    "|bias| must be < amplitude = {} so the relay changes sign",
                    self.amplitude
                ),
            ));
        }
        if self.measure_cycles < 5 {
            return Err(Invalid::new(
                "measure_cycles",
                self.measure_cycles,
                "must be >= 5 (SPEC §7.6: average at least 5 cycles)",
            ));
        }
        positive("timeout_s", self.timeout_s)
    }
}

/// What the relay experiment measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelayResult {
    /// Ultimate gain, %/deg.
    pub ku: f64,
    /// Ultimate period, s.
    pub tu_s: f64,
    /// Mean oscillation amplitude a (half peak-to-peak), deg.
    pub amplitude_deg: f64,
    /// Number of cycles averaged.
    pub cycles: u32,
}

/// The relay auto-tuner: a pure step core like the controllers.
#[derive(Debug, Clone)]
pub struct RelayTuner {
    cfg: RelayConfig,
    started: bool,
    start_time_s: f64,
    high: bool,
    cycle_start_s: Option<f64>,
    cycle_max_deg: f64,
    cycle_min_deg: f64,
    cycles_completed: u32,
    measured: u32,
    sum_period_s: f64,
    sum_amplitude_deg: f64,
    result: Option<RelayResult>,
    timed_out: bool,
}

impl RelayTuner {
    /// The config is validated by the caller's config load; an invalid one is used as is.
    pub fn new(cfg: RelayConfig) -> Self {
        Self {
            cfg,
            started: false,
            start_time_s: 0.0,
            high: true,
            cycle_start_s: None,
            cycle_max_deg: f64::NEG_INFINITY,
            cycle_min_deg: f64::INFINITY,
            cycles_completed: 0,
            measured: 0,
            sum_period_s: 0.0,
            sum_amplitude_deg: 0.0,
            result: None,
            timed_out: false,
        }
    }

    pub fn config(&self) -> &RelayConfig {
        &self.cfg
    }

    /// Ku, Tu once `measure_cycles` cycles after the transient have been seen.
    pub fn result(&self) -> Option<RelayResult> {
        self.result
    }

    /// True once `timeout_s` passed without a result; the output is then Hold.
    pub fn timed_out(&self) -> bool {
        self.timed_out
    }

    /// Complete cycles seen so far (including the discarded ones).
    pub fn cycles_completed(&self) -> u32 {
        self.cycles_completed
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.cfg.clone());
    }

    fn on_rise(&mut self, time_s: f64, angle_deg: f64) {
        if let Some(t0) = self.cycle_start_s {
            self.cycles_completed += 1;
            if self.cycles_completed > self.cfg.discard_cycles && self.result.is_none() {
                self.sum_period_s += time_s - t0;
                self.sum_amplitude_deg += 0.5 * (self.cycle_max_deg - self.cycle_min_deg);
                self.measured += 1;
                if self.measured >= self.cfg.measure_cycles {
                    let n = f64::from(self.measured);
                    let a = self.sum_amplitude_deg / n;
                    let root = a * a - self.cfg.hysteresis_deg * self.cfg.hysteresis_deg;
                    if root > 0.0 {
                        self.result = Some(RelayResult {
                            ku: 4.0 * 100.0 * self.cfg.amplitude
                                / (std::f64::consts::PI * root.sqrt()),
                            tu_s: self.sum_period_s / n,
                            amplitude_deg: a,
                            cycles: self.measured,
                        });
                    }
                }
            }
        }
        self.cycle_start_s = Some(time_s);
        self.cycle_max_deg = angle_deg;
        self.cycle_min_deg = angle_deg;
    }

    /// One sample. Uses `time_s`, `angle_deg` of the input (the reference is ignored: the
    /// relay's setpoint is config).
    pub fn step(&mut self, input: &ControlInput) -> ControlOutput {
        let (t, angle) = (input.time_s, input.angle_deg);
        if !(t.is_finite() && angle.is_finite()) || self.timed_out {
            return ControlOutput::HOLD;
        }
        let cfg = &self.cfg;
        if !self.started {
            self.started = true;
            self.start_time_s = t;
            self.high = angle < cfg.setpoint_deg;
        }
        if self.result.is_none() && t - self.start_time_s > cfg.timeout_s {
            self.timed_out = true;
            return ControlOutput::HOLD;
        }
        self.cycle_max_deg = self.cycle_max_deg.max(angle);
        self.cycle_min_deg = self.cycle_min_deg.min(angle);
        if self.high && angle > cfg.setpoint_deg + cfg.hysteresis_deg {
            self.high = false;
        } else if !self.high && angle < cfg.setpoint_deg - cfg.hysteresis_deg {
            self.high = true;
            self.on_rise(t, angle);
        }
        let d = self.cfg.amplitude;
        let u = self.cfg.bias + if self.high { d } else { -d };
        signed_duty_output(u)
    }
}

/// Ziegler–Nichols PID from the relay result: Kp = 0.6 Ku, Ti = 0.5 Tu, Td = 0.125 Tu,
/// Ki = Kp/Ti, Kd = Kp·Td (units follow Ku: %/deg, %/(deg·s), %·s/deg).
pub fn ziegler_nichols(r: &RelayResult) -> PidGains {
    let kp = 0.6 * r.ku;
    let ti = 0.5 * r.tu_s;
    let td = 0.125 * r.tu_s;
    PidGains {
        kp,
        ki: kp / ti,
        kd: kp * td,
    }
}

/// Tyreus–Luyben PID (less aggressive): Kp = Ku/2.2, Ti = 2.2 Tu, Td = Tu/6.3.
pub fn tyreus_luyben(r: &RelayResult) -> PidGains {
    let kp = r.ku / 2.2;
    let ti = 2.2 * r.tu_s;
    let td = r.tu_s / 6.3;
    PidGains {
        kp,
        ki: kp / ti,
        kd: kp * td,
    }
}

/// The paper's hand refinement: scale each gain.
pub fn refine(gains: PidGains, scales: &PidRefinement) -> PidGains {
    PidGains {
        kp: gains.kp * scales.kp_scale,
        ki: gains.ki * scales.ki_scale,
        kd: gains.kd * scales.kd_scale,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mode;

    fn at(t: f64, angle: f64) -> ControlInput {
        ControlInput {
            time_s: t,
            angle_deg: angle,
            ..ControlInput::default()
        }
    }

    #[test]
    fn tuning_rules_match_the_reference_numbers() {
        // SPEC §7.6: Ku ≈ 20 %/deg, Tu ≈ 0.41 s → ZN Kp 12, Ki 59, Kd 0.61.
        let r = RelayResult {
            ku: 20.0,
            tu_s: 0.41,
            amplitude_deg: 3.18,
            cycles: 6,
        };
        let zn = ziegler_nichols(&r);
        assert!((zn.kp - 12.0).abs() < 1e-12);
        assert!((zn.ki - 12.0 / 0.205).abs() < 1e-12 && (zn.ki - 58.54).abs() < 0.01);
        assert!((zn.kd - 12.0 * 0.05125).abs() < 1e-12 && (zn.kd - 0.615).abs() < 1e-3);
        let tl = tyreus_luyben(&r);
        assert!((tl.kp - 20.0 / 2.2).abs() < 1e-12);
        assert!((tl.ki - tl.kp / (2.2 * 0.41)).abs() < 1e-12);
        assert!((tl.kd - tl.kp * 0.41 / 6.3).abs() < 1e-12);
        let refined = refine(
            zn,
            &PidRefinement {
                kp_scale: 1.5,
                ki_scale: 2.0,
                kd_scale: 1.0,
            },
        );
        // The reference's T1/T2 gains: Kp 18, Ki 117, Kd 0.61.
        assert!((refined.kp - 18.0).abs() < 1e-12);
        assert!((refined.ki - 117.07).abs() < 0.01);
        assert_eq!(refined.kd, zn.kd);
    }

    #[test]
    fn relay_switches_with_hysteresis() {
        let mut r = RelayTuner::new(RelayConfig::default());
        assert_eq!(r.step(&at(0.0, 0.0)).duty, [0.5, 0.0]);
        assert_eq!(r.step(&at(0.005, 40.4)).mode, Mode::Charge);
        assert_eq!(r.step(&at(0.010, 40.6)).duty, [0.0, 0.5]);
        assert_eq!(r.step(&at(0.015, 39.6)).mode, Mode::Exhaust);
        assert_eq!(r.step(&at(0.020, 39.4)).duty, [0.5, 0.0]);
        let biased = RelayConfig {
            bias: 0.1,
            ..RelayConfig::default()
        };
        let mut r = RelayTuner::new(biased);
        assert_eq!(r.step(&at(0.0, 0.0)).duty, [0.6, 0.0]);
        assert_eq!(r.step(&at(0.005, 41.0)).duty, [0.0, 0.4]);
    }

    /// Integrator with a pure delay, θ̇ = K·u(t − L): a relay with hysteresis εh gives, in
    /// continuous time, a = εh + K·d·L and Tu = 4a/(K·d). Sampled at 5 ms with 0.25° per sample,
    /// the switching threshold is overshot by up to one sample (0.25°).
    #[test]
    fn relay_measures_an_integrator_with_delay() {
        let (k, delay) = (100.0, 10usize);
        let cfg = RelayConfig::default();
        let mut tuner = RelayTuner::new(cfg.clone());
        let mut queue = [0.0f64; 10];
        let mut angle = 0.0;
        let ts = 0.005;
        let mut k_step = 0usize;
        while tuner.result().is_none() && k_step < 20_000 {
            let t = k_step as f64 * ts;
            let out = tuner.step(&at(t, angle));
            let u = out.duty[0] - out.duty[1];
            let applied = queue[k_step % delay];
            queue[k_step % delay] = u;
            angle += k * applied * ts;
            k_step += 1;
        }
        let r = tuner.result().expect("relay result");
        assert_eq!(r.cycles, cfg.measure_cycles);
        assert_eq!(
            tuner.cycles_completed(),
            cfg.discard_cycles + cfg.measure_cycles
        );
        // a = 0.5 + 100·0.5·0.05 = 3.0 plus < 0.25 (+ one sample's move) of threshold overshoot.
        assert!(r.amplitude_deg >= 3.0 && r.amplitude_deg <= 3.5, "{r:?}");
        let tu = 4.0 * r.amplitude_deg / (k * 0.5);
        assert!((r.tu_s - tu).abs() <= 0.011, "{r:?} vs Tu {tu}");
        let ku = 4.0 * 50.0 / (std::f64::consts::PI * (r.amplitude_deg.powi(2) - 0.25).sqrt());
        assert!((r.ku - ku).abs() < 1e-9);
        // For a = 3.25 (one full sample of overshoot) Ku = 200/(π·√10.3125) = 19.82 %/deg.
        assert!(r.ku > 18.0 && r.ku < 21.5, "{r:?}");
    }

    #[test]
    fn relay_times_out_to_hold() {
        let mut tuner = RelayTuner::new(RelayConfig {
            timeout_s: 1.0,
            ..RelayConfig::default()
        });
        // An angle stuck below the setpoint never oscillates.
        for k in 0..=200 {
            tuner.step(&at(k as f64 * 0.005, 10.0));
        }
        assert!(!tuner.timed_out());
        let out = tuner.step(&at(1.01, 10.0));
        assert!(tuner.timed_out());
        assert_eq!((out.mode, out.duty), (Mode::Hold, [0.0, 0.0]));
        assert!(tuner.result().is_none());
    }

    #[test]
    fn validation_names_fields() {
        let bad = RelayConfig {
            measure_cycles: 4,
            ..RelayConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "measure_cycles");
        let bad = RelayConfig {
            bias: 0.5,
            ..RelayConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "bias");
        RelayConfig::default().validate().unwrap();
    }
}

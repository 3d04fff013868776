//! Working-mode selection (SPEC §7.5): which valve the duty goes to.
//!
//! With two on/off valves only one may be driven at a time; switching between them on every
//! sample wastes air and chatters. The paper selects the mode from a table ([31]) that is not in
//! its text, so two rules are offered and chosen by config:
//!
//! - **rate** (default): from the sign of the desired pressure rate ρ = Ṗvdc − γ̂3·S1/w2 − K2·S2
//!   (the numerator of the duty law without the valve terms). Charge when ρ > r_out, Exhaust
//!   when ρ < −r_out, Hold once ρ falls inside the inner band. The reference study needed it for
//!   the paper's claims on the step trajectories.
//! - **table**: from the desired velocity θ̇d and the tracking error e = x1 − θd, exactly the table
//!   of SPEC §7.5 with the hysteresis band e_in/e_out. It never goes straight from charging to
//!   exhausting (on a monotone segment the table cannot ask for it, elsewhere it passes through
//!   Hold for one dwell).
//!
//! Both rules keep a new mode for at least `dwell_samples` samples (one 60 Hz PWM period is
//! 3.3 samples at 200 Hz, hence 4): a valve latches its duty at the carrier edge, so a mode that
//! lasts less than a period may never reach the valve.
//!
//! Choices where SPEC is terse, documented here:
//! - rate rule, leaving Charge: Hold as soon as ρ < r_in (not only |ρ| < r_in), so a sampled ρ
//!   that jumps from above r_out to between −r_out and −r_in does not keep charging while the
//!   desired pressure falls; symmetric for Exhaust. Between r_in and r_out (same sign) the mode
//!   is kept: that is the hysteresis.
//! - table rule: δv is a plain threshold on θ̇d (the hysteresis is in the error band and in the
//!   dwell). "Enter Hold when |e| < e_in" from Charge is implemented as e > −e_in (the error has
//!   come up out of the negative side), from Exhaust as e < e_in, so a sampled error that skips
//!   across the inner band still reaches Hold.
//! - A non-finite input selects Hold immediately, whatever the dwell: a fault closes both valves.

use frsba_config::{Invalid, Validate, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::Mode;

/// Thresholds of the rate rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateRule {
    /// Inner threshold on |ρ|: Hold once ρ is inside it, kPa/s.
    pub r_in_kpa_s: f64,
    /// Outer threshold: Charge when ρ > r_out, Exhaust when ρ < −r_out, kPa/s.
    pub r_out_kpa_s: f64,
    /// Minimum number of samples a new mode is kept.
    pub dwell_samples: u32,
}

impl Default for RateRule {
    /// SPEC §7.5: r_in = 2, r_out = 5 kPa/s, dwell 4 samples.
    fn default() -> Self {
        Self {
            r_in_kpa_s: 2.0,
            r_out_kpa_s: 5.0,
            dwell_samples: 4,
        }
    }
}

impl Validate for RateRule {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("r_in_kpa_s", self.r_in_kpa_s)?;
        positive("r_out_kpa_s", self.r_out_kpa_s)?;
        if self.r_in_kpa_s > self.r_out_kpa_s {
            return Err(Invalid::new(
                "r_in_kpa_s",
                self.r_in_kpa_s,
                format!("must be <= r_out_kpa_s = {}", self.r_out_kpa_s),
            ));
        }
        Ok(())
    }
}

/// Thresholds of the velocity/error table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableRule {
    /// |θ̇d| above which the trajectory counts as rising or falling, deg/s.
    pub delta_v_dps: f64,
    /// Inner half-width of the error band (enter Hold), deg.
    pub e_in_deg: f64,
    /// Outer half-width of the error band (leave Hold), deg.
    pub e_out_deg: f64,
    /// Minimum number of samples a new mode is kept.
    pub dwell_samples: u32,
}

impl Default for TableRule {
    /// SPEC §7.5: δv = 2 deg/s, e_in = 0.3°, e_out = 0.6°, dwell one PWM period = 4 samples.
    fn default() -> Self {
        Self {
            delta_v_dps: 2.0,
            e_in_deg: 0.3,
            e_out_deg: 0.6,
            dwell_samples: 4,
        }
    }
}

impl Validate for TableRule {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("delta_v_dps", self.delta_v_dps)?;
        non_negative("e_in_deg", self.e_in_deg)?;
        positive("e_out_deg", self.e_out_deg)?;
        if self.e_in_deg > self.e_out_deg {
            return Err(Invalid::new(
                "e_in_deg",
                self.e_in_deg,
                format!("must be <= e_out_deg = {}", self.e_out_deg),
            ));
        }
        Ok(())
    }
}

/// Which rule selects the mode; in TOML `rule = "rate"` or `rule = "table"` beside the fields.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "snake_case", deny_unknown_fields)]
pub enum ModeConfig {
    Rate(RateRule),
    Table(TableRule),
}

impl Default for ModeConfig {
    fn default() -> Self {
        ModeConfig::Rate(RateRule::default())
    }
}

impl ModeConfig {
    pub fn dwell_samples(&self) -> u32 {
        match self {
            ModeConfig::Rate(r) => r.dwell_samples,
            ModeConfig::Table(t) => t.dwell_samples,
        }
    }
}

impl Validate for ModeConfig {
    fn validate(&self) -> Result<(), Invalid> {
        match self {
            ModeConfig::Rate(r) => r.validate(),
            ModeConfig::Table(t) => t.validate(),
        }
    }
}

/// What the selector looks at; each rule reads its own fields.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModeInput {
    /// Desired pressure rate ρ, kPa/s (rate rule).
    pub rho_kpa_s: f64,
    /// Desired angular velocity θ̇d, deg/s (table rule).
    pub ref_rate_dps: f64,
    /// Tracking error e = x1 − θd, deg (table rule).
    pub error_deg: f64,
}

/// The mode the rate rule asks for, given the current one (no dwell).
pub fn rate_rule_target(current: Mode, rho_kpa_s: f64, rule: &RateRule) -> Mode {
    if !rho_kpa_s.is_finite() {
        return Mode::Hold;
    }
    if rho_kpa_s > rule.r_out_kpa_s {
        return Mode::Charge;
    }
    if rho_kpa_s < -rule.r_out_kpa_s {
        return Mode::Exhaust;
    }
    match current {
        Mode::Charge if rho_kpa_s < rule.r_in_kpa_s => Mode::Hold,
        Mode::Exhaust if rho_kpa_s > -rule.r_in_kpa_s => Mode::Hold,
        other => other,
    }
}

/// The mode the table of SPEC §7.5 asks for, given the current one (no dwell, no via-Hold).
pub fn table_rule_target(
    current: Mode,
    ref_rate_dps: f64,
    error_deg: f64,
    rule: &TableRule,
) -> Mode {
    if !(ref_rate_dps.is_finite() && error_deg.is_finite()) {
        return Mode::Hold;
    }
    let e = error_deg;
    let below = e < -rule.e_out_deg;
    let above = e > rule.e_out_deg;
    if ref_rate_dps > rule.delta_v_dps {
        // Rising: charge, unless ahead of the reference (e > e_out), or holding because ahead
        // and not yet back inside the inner band.
        if below {
            Mode::Charge
        } else if above || (current == Mode::Hold && e > rule.e_in_deg) {
            Mode::Hold
        } else {
            Mode::Charge
        }
    } else if ref_rate_dps < -rule.delta_v_dps {
        // Falling: exhaust, unless behind the reference (e < −e_out), or holding because behind
        // and not yet back inside the inner band.
        if above {
            Mode::Exhaust
        } else if below || (current == Mode::Hold && e < -rule.e_in_deg) {
            Mode::Hold
        } else {
            Mode::Exhaust
        }
    } else if below {
        Mode::Charge
    } else if above {
        Mode::Exhaust
    } else {
        // Still reference, error in the band: Hold, entered through the inner band.
        match current {
            Mode::Charge if e < -rule.e_in_deg => Mode::Charge,
            Mode::Exhaust if e > rule.e_in_deg => Mode::Exhaust,
            _ => Mode::Hold,
        }
    }
}

/// The working-mode state machine: a rule, the current mode and its age.
#[derive(Debug, Clone)]
pub struct ModeSelector {
    cfg: ModeConfig,
    mode: Mode,
    samples_in_mode: u32,
}

impl ModeSelector {
    /// Starts in Hold, free to switch on the first sample.
    pub fn new(cfg: ModeConfig) -> Self {
        Self {
            cfg,
            mode: Mode::Hold,
            samples_in_mode: cfg.dwell_samples(),
        }
    }

    pub fn config(&self) -> &ModeConfig {
        &self.cfg
    }

    /// The mode chosen by the last step (Hold before the first).
    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    /// Select the mode for this sample.
    pub fn step(&mut self, input: &ModeInput) -> Mode {
        let finite = input.rho_kpa_s.is_finite()
            && input.ref_rate_dps.is_finite()
            && input.error_deg.is_finite();
        let (target, via_hold) = match &self.cfg {
            _ if !finite => (Mode::Hold, false),
            ModeConfig::Rate(rule) => (rate_rule_target(self.mode, input.rho_kpa_s, rule), false),
            ModeConfig::Table(rule) => (
                table_rule_target(self.mode, input.ref_rate_dps, input.error_deg, rule),
                true,
            ),
        };
        let target =
            if via_hold && target != Mode::Hold && self.mode != Mode::Hold && target != self.mode {
                Mode::Hold
            } else {
                target
            };
        let may_switch = !finite || self.samples_in_mode >= self.cfg.dwell_samples();
        if may_switch && target != self.mode {
            self.mode = target;
            self.samples_in_mode = 1;
        } else {
            self.samples_in_mode = self.samples_in_mode.saturating_add(1);
        }
        self.mode
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rate(rho: f64) -> ModeInput {
        ModeInput {
            rho_kpa_s: rho,
            ..ModeInput::default()
        }
    }

    fn table(v: f64, e: f64) -> ModeInput {
        ModeInput {
            rho_kpa_s: 0.0,
            ref_rate_dps: v,
            error_deg: e,
        }
    }

    fn no_dwell_rate() -> ModeSelector {
        ModeSelector::new(ModeConfig::Rate(RateRule {
            dwell_samples: 1,
            ..RateRule::default()
        }))
    }

    fn no_dwell_table() -> ModeSelector {
        ModeSelector::new(ModeConfig::Table(TableRule {
            dwell_samples: 1,
            ..TableRule::default()
        }))
    }

    #[test]
    fn rate_rule_thresholds_and_hysteresis() {
        let mut s = no_dwell_rate();
        // From Hold, |ρ| up to r_out = 5 stays Hold.
        assert_eq!(s.step(&rate(4.9)), Mode::Hold);
        assert_eq!(s.step(&rate(-4.9)), Mode::Hold);
        assert_eq!(s.step(&rate(5.1)), Mode::Charge);
        // Between r_in and r_out: keep charging (hysteresis).
        assert_eq!(s.step(&rate(3.0)), Mode::Charge);
        assert_eq!(s.step(&rate(2.01)), Mode::Charge);
        assert_eq!(s.step(&rate(1.99)), Mode::Hold);
        assert_eq!(s.step(&rate(4.0)), Mode::Hold);
        assert_eq!(s.step(&rate(-5.1)), Mode::Exhaust);
        assert_eq!(s.step(&rate(-2.5)), Mode::Exhaust);
        assert_eq!(s.step(&rate(-1.9)), Mode::Hold);
        // Charge straight to Exhaust is allowed by the rate rule when ρ < −r_out.
        assert_eq!(s.step(&rate(6.0)), Mode::Charge);
        assert_eq!(s.step(&rate(-6.0)), Mode::Exhaust);
        // A sampled jump from charging to a falling ρ inside (−r_out, −r_in) holds.
        assert_eq!(s.step(&rate(6.0)), Mode::Charge);
        assert_eq!(s.step(&rate(-3.0)), Mode::Hold);
    }

    #[test]
    fn rate_rule_dwell_keeps_a_new_mode_four_samples() {
        let mut s = ModeSelector::new(ModeConfig::default());
        assert_eq!(s.step(&rate(10.0)), Mode::Charge); // switch at k = 0 (free at start)
        for k in 1..4 {
            assert_eq!(
                s.step(&rate(0.0)),
                Mode::Charge,
                "k = {k}: dwell must hold the mode"
            );
        }
        assert_eq!(s.step(&rate(0.0)), Mode::Hold, "k = 4: dwell over");
        for k in 5..8 {
            assert_eq!(s.step(&rate(-10.0)), Mode::Hold, "k = {k}");
        }
        assert_eq!(s.step(&rate(-10.0)), Mode::Exhaust);
        // A fault overrides the dwell.
        assert_eq!(s.step(&rate(f64::NAN)), Mode::Hold);
    }

    #[test]
    fn table_matches_spec_cells_from_hold() {
        let r = TableRule::default();
        let h = Mode::Hold;
        // Rows θ̇d > δv, |θ̇d| ≤ δv, θ̇d < −δv; columns e < −e_out, band, e > e_out.
        assert_eq!(table_rule_target(h, 5.0, -1.0, &r), Mode::Charge);
        assert_eq!(table_rule_target(h, 5.0, 0.0, &r), Mode::Charge);
        assert_eq!(table_rule_target(h, 5.0, 1.0, &r), Mode::Hold);
        assert_eq!(table_rule_target(h, 0.0, -1.0, &r), Mode::Charge);
        assert_eq!(table_rule_target(h, 0.0, 0.0, &r), Mode::Hold);
        assert_eq!(table_rule_target(h, 0.0, 1.0, &r), Mode::Exhaust);
        assert_eq!(table_rule_target(h, -5.0, -1.0, &r), Mode::Hold);
        assert_eq!(table_rule_target(h, -5.0, 0.0, &r), Mode::Exhaust);
        assert_eq!(table_rule_target(h, -5.0, 1.0, &r), Mode::Exhaust);
        // δv is the boundary of the still row.
        assert_eq!(table_rule_target(h, 2.0, 0.0, &r), Mode::Hold);
        assert_eq!(table_rule_target(h, 2.01, 0.0, &r), Mode::Charge);
        assert_eq!(table_rule_target(h, -2.01, 0.0, &r), Mode::Exhaust);
    }

    #[test]
    fn table_band_hysteresis() {
        let r = TableRule::default();
        // Rising, holding because ahead: stay Hold while e > e_in, charge once e ≤ e_in.
        assert_eq!(table_rule_target(Mode::Hold, 5.0, 0.5, &r), Mode::Hold);
        assert_eq!(table_rule_target(Mode::Hold, 5.0, 0.31, &r), Mode::Hold);
        assert_eq!(table_rule_target(Mode::Hold, 5.0, 0.29, &r), Mode::Charge);
        assert_eq!(table_rule_target(Mode::Charge, 5.0, 0.5, &r), Mode::Charge);
        // Falling, holding because behind: stay Hold while e < −e_in.
        assert_eq!(table_rule_target(Mode::Hold, -5.0, -0.5, &r), Mode::Hold);
        assert_eq!(
            table_rule_target(Mode::Hold, -5.0, -0.29, &r),
            Mode::Exhaust
        );
        assert_eq!(
            table_rule_target(Mode::Exhaust, -5.0, -0.5, &r),
            Mode::Exhaust
        );
        // Still: enter Hold only through |e| < e_in, leave only beyond e_out.
        assert_eq!(table_rule_target(Mode::Charge, 0.0, -0.5, &r), Mode::Charge);
        assert_eq!(table_rule_target(Mode::Charge, 0.0, -0.29, &r), Mode::Hold);
        assert_eq!(
            table_rule_target(Mode::Exhaust, 0.0, 0.5, &r),
            Mode::Exhaust
        );
        assert_eq!(table_rule_target(Mode::Exhaust, 0.0, 0.29, &r), Mode::Hold);
        assert_eq!(table_rule_target(Mode::Hold, 0.0, 0.59, &r), Mode::Hold);
        assert_eq!(table_rule_target(Mode::Hold, 0.0, -0.59, &r), Mode::Hold);
        assert_eq!(table_rule_target(Mode::Hold, 0.0, 0.61, &r), Mode::Exhaust);
        // A sampled error that skipped the inner band from charging still holds.
        assert_eq!(table_rule_target(Mode::Charge, 0.0, 0.5, &r), Mode::Hold);
    }

    #[test]
    fn table_passes_through_hold_and_respects_dwell() {
        let mut s = no_dwell_table();
        assert_eq!(s.step(&table(0.0, -1.0)), Mode::Charge);
        // Error jumps across the whole band: the table asks Exhaust, the selector holds first.
        assert_eq!(s.step(&table(0.0, 1.0)), Mode::Hold);
        assert_eq!(s.step(&table(0.0, 1.0)), Mode::Exhaust);

        let mut s = ModeSelector::new(ModeConfig::Table(TableRule::default()));
        assert_eq!(s.step(&table(0.0, -1.0)), Mode::Charge);
        for _ in 0..3 {
            assert_eq!(s.step(&table(0.0, 0.0)), Mode::Charge);
        }
        assert_eq!(s.step(&table(0.0, 0.0)), Mode::Hold);
    }

    #[test]
    fn table_never_charges_to_exhaust_on_a_monotone_segment() {
        // A rising then a falling segment with an error wandering over ±3°, sampled at 200 Hz:
        // the charge/exhaust sequence must always have a Hold between Charge and Exhaust, and a
        // rising segment must never exhaust, a falling one never charge.
        for dwell in [1, 4] {
            let mut s = ModeSelector::new(ModeConfig::Table(TableRule {
                dwell_samples: dwell,
                ..TableRule::default()
            }));
            let mut last = Mode::Hold;
            for k in 0..4000 {
                let t = k as f64 * 0.005;
                let v = if k < 2000 { 10.0 } else { -10.0 };
                let e = 3.0 * (7.0 * t).sin() * (1.3 * t).cos() + 0.2 * (53.0 * t).sin();
                let m = s.step(&table(v, e));
                if v > 0.0 {
                    assert_ne!(m, Mode::Exhaust, "rising segment exhausted at k = {k}");
                } else if k > 2000 + dwell as usize {
                    assert_ne!(m, Mode::Charge, "falling segment charged at k = {k}");
                }
                assert!(
                    !matches!(
                        (last, m),
                        (Mode::Charge, Mode::Exhaust) | (Mode::Exhaust, Mode::Charge)
                    ),
                    "direct switch at k = {k}"
                );
                last = m;
            }
        }
    }

    #[test]
    fn config_parses_both_rules_and_rejects_unknown_fields() {
        let rate: ModeConfig = toml::from_str(
            "rule = \"rate\"\nr_in_kpa_s = 2.0\nr_out_kpa_s = 5.0\ndwell_samples = 4\n",
        )
        .unwrap();
        assert_eq!(rate, ModeConfig::default());
        let tab: ModeConfig = toml::from_str(
            "rule = \"table\"\ndelta_v_dps = 2.0\ne_in_deg = 0.3\ne_out_deg = 0.6\ndwell_samples = 4\n",
        )
        .unwrap();
        assert_eq!(tab, ModeConfig::Table(TableRule::default()));
        assert!(
            toml::from_str::<ModeConfig>("rule = \"rate\"\nr_in_kpa_s = 2.0\nr_out_kpa_s = 5.0\ndwell_samples = 4\nextra = 1\n")
                .is_err()
        );
        assert!(toml::from_str::<ModeConfig>("rule = \"other\"\n").is_err());
        let bad = ModeConfig::Rate(RateRule {
            r_in_kpa_s: 6.0,
            ..RateRule::default()
        });
        assert_eq!(bad.validate().unwrap_err().field, "r_in_kpa_s");
        let bad = ModeConfig::Table(TableRule {
            e_out_deg: 0.0,
            e_in_deg: 0.0,
            ..TableRule::default()
        });
        assert_eq!(bad.validate().unwrap_err().field, "e_out_deg");
    }
}

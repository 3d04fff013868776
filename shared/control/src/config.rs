//! `config/control.toml`: every controller's settings in one typed, validated file.
//!
//! Tables: `[arc]` (with `[arc.mode]`), `[smc]` (same shape, Γ must be all zero: SMC *is* the
//! ARC law without adaptation, SPEC §7.6 C2), `[pid]` (all but the gains, which the relay test
//! produces, plus `[pid.refinement.steps]` and `[pid.refinement.tracking]`), `[relay]`,
//! `[pressure_loop]` (with `[pressure_loop.mode]`). Errors name the dotted field.

use std::path::Path;

use frsba_config::{ConfigError, Invalid, Validate};
use serde::{Deserialize, Serialize};

use crate::arc::ArcConfig;
use crate::pid::PidBaseConfig;
use crate::pressure_loop::PressureLoopConfig;
use crate::relay::RelayConfig;

/// The whole `control.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    pub arc: ArcConfig,
    pub smc: ArcConfig,
    pub pid: PidBaseConfig,
    pub relay: RelayConfig,
    pub pressure_loop: PressureLoopConfig,
}

impl Default for ControlConfig {
    /// SPEC §7.6 defaults.
    fn default() -> Self {
        Self {
            arc: ArcConfig::default(),
            smc: ArcConfig::smc_default(),
            pid: PidBaseConfig::default(),
            relay: RelayConfig::default(),
            pressure_loop: PressureLoopConfig::default(),
        }
    }
}

impl ControlConfig {
    /// Read, parse and validate a `control.toml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        frsba_config::load(path)
    }
}

impl Validate for ControlConfig {
    fn validate(&self) -> Result<(), Invalid> {
        self.arc.validate().map_err(|e| e.within("arc"))?;
        self.smc.validate().map_err(|e| e.within("smc"))?;
        for (j, &g) in self.smc.adaptation_rate.iter().enumerate() {
            if g != 0.0 {
                return Err(Invalid::new(
                    format!("smc.adaptation_rate[{j}]"),
                    g,
                    "must be 0: SMC is the ARC law with Γ = 0 (adaptive gains belong in [arc])",
                ));
            }
        }
        self.pid.validate().map_err(|e| e.within("pid"))?;
        self.relay.validate().map_err(|e| e.within("relay"))?;
        self.pressure_loop
            .validate()
            .map_err(|e| e.within("pressure_loop"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mode::{ModeConfig, TableRule};
    use std::path::PathBuf;

    fn shipped() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/control.toml")
    }

    #[test]
    fn shipped_file_differs_from_the_spec_defaults_only_where_tuned() {
        // config/control.toml keeps SPEC §7.6 except the robust-term widths ε1, ε2 and the
        // adaptation rates, tuned on the simulated plant (docs/tuning.md).
        let mut cfg = ControlConfig::load(&shipped()).unwrap();
        let spec = ControlConfig::default();
        for law in [&mut cfg.arc, &mut cfg.smc] {
            assert!(law.eps1 > 0.0 && law.eps2 > 0.0);
            law.eps1 = spec.arc.eps1;
            law.eps2 = spec.arc.eps2;
        }
        assert_eq!(cfg.smc.adaptation_rate, [0.0; 5]);
        cfg.arc.adaptation_rate = spec.arc.adaptation_rate;
        // [arc.drift]: the remedies against parameter drift, chosen by measurement
        // (docs/tuning.md §4); SPEC has none. [smc] does not adapt, so it has none either.
        assert_eq!(cfg.smc.drift, spec.smc.drift);
        cfg.arc.drift = spec.arc.drift;
        assert_eq!(cfg, spec);
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let text = toml::to_string(&ControlConfig::default()).unwrap();
        let back: ControlConfig = frsba_config::from_str(&text, Path::new("x.toml")).unwrap();
        assert_eq!(back, ControlConfig::default());
    }

    fn edited(from: &str, to: &str) -> String {
        let text = std::fs::read_to_string(shipped()).unwrap();
        assert!(text.contains(from), "`{from}` not in control.toml");
        text.replacen(from, to, 1)
    }

    #[test]
    fn smc_with_adaptation_is_rejected_by_dotted_field() {
        // The all-zero Γ appears first in [smc] ([arc] has 0.005).
        let bad = edited(
            "adaptation_rate = [0.0, 0.0, 0.0, 0.0, 0.0]",
            "adaptation_rate = [0.005, 0.0, 0.0, 0.0, 0.0]",
        );
        let err =
            frsba_config::from_str::<ControlConfig>(&bad, Path::new("control.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("`smc.adaptation_rate[0]` = 0.005"), "{msg}");
    }

    #[test]
    fn bad_values_name_their_field() {
        let cases = [
            ("eps1 = 3.0e9", "eps1 = -1.0", "arc.eps1"),
            (
                "r_out_kpa_s = 5.0",
                "r_out_kpa_s = 1.0",
                "arc.mode.r_in_kpa_s",
            ),
            (
                "derivative_lowpass_hz = 40.0",
                "derivative_lowpass_hz = 0.0",
                "pid.derivative_lowpass_hz",
            ),
            (
                "measure_cycles = 6",
                "measure_cycles = 2",
                "relay.measure_cycles",
            ),
        ];
        for (from, to, field) in cases {
            let err = frsba_config::from_str::<ControlConfig>(
                &edited(from, to),
                Path::new("control.toml"),
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains(&format!("`{field}`")), "{err}");
        }
        let mut cfg = ControlConfig::default();
        cfg.pressure_loop.k2 = 0.0;
        assert_eq!(cfg.validate().unwrap_err().field, "pressure_loop.k2");
        cfg = ControlConfig::default();
        cfg.pid.refinement.steps.kp_scale = f64::NAN;
        assert_eq!(
            cfg.validate().unwrap_err().field,
            "pid.refinement.steps.kp_scale"
        );
        cfg = ControlConfig::default();
        cfg.arc.adaptation_rate[4] = -0.1;
        assert_eq!(cfg.validate().unwrap_err().field, "arc.adaptation_rate[4]");
    }

    #[test]
    fn drift_fields_name_their_dotted_field_and_are_optional() {
        for (from, to, field) in [
            (
                "sigma_per_s = ",
                "sigma_per_s = -1.0 #",
                "arc.drift.sigma_per_s",
            ),
            (
                "dead_zone_dps = ",
                "dead_zone_dps = nan #",
                "arc.drift.dead_zone_dps",
            ),
            (
                "excitation_min = ",
                "excitation_min = 2.0 #",
                "arc.drift.excitation_min",
            ),
        ] {
            let err = frsba_config::from_str::<ControlConfig>(
                &edited(from, to),
                Path::new("control.toml"),
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains(&format!("`{field}`")), "{err}");
        }
        let err = frsba_config::from_str::<ControlConfig>(
            &edited("[arc.drift]\n", "[arc.drift]\nleak = 1.0\n"),
            Path::new("control.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("leak"), "{err}");
        // Without the table: no remedy (the plain projected gradient).
        let text = std::fs::read_to_string(shipped()).unwrap();
        let start = text.find("[arc.drift]").unwrap();
        let end = start + text[start..].find("\n[smc]").unwrap();
        let without = format!("{}{}", &text[..start], &text[end..]);
        let cfg: ControlConfig =
            frsba_config::from_str(&without, Path::new("control.toml")).unwrap();
        assert_eq!(cfg.arc.drift, crate::DriftConfig::default());
    }

    #[test]
    fn unknown_field_is_rejected_and_table_rule_parses() {
        let err = frsba_config::from_str::<ControlConfig>(
            &edited("[relay]\n", "[relay]\nsetpoint = 3.0\n"),
            Path::new("control.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("setpoint"), "{err}");
        let mut cfg = ControlConfig::default();
        cfg.arc.mode = ModeConfig::Table(TableRule::default());
        let text = toml::to_string(&cfg).unwrap();
        let back: ControlConfig = frsba_config::from_str(&text, Path::new("x.toml")).unwrap();
        assert_eq!(back.arc.mode, ModeConfig::Table(TableRule::default()));
    }
}

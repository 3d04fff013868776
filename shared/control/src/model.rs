//! What the controller knows of the plant.
//!
//! The identification writes a model file (SPEC §5); the lead converts it to a
//! [`ControllerModel`]. The controller never sees the truth: it works with a nominal γ, the
//! parameter set Ωγ = {γmin ≤ γ ≤ γmax} and the valve constants. Keeping this a plain struct
//! (not the identification's file type) keeps the controller crate independent of the
//! identification crate.

use frsba_config::{Invalid, Validate, bounds_contain, finite, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

/// The plant model of SPEC Eqs. 9–10 as the controller uses it.
///
/// γ = [γ1, γ2, γ3, γ4, γ5] = [a0 s⁻², a1 s⁻¹, b0 deg/(kPa·s²), R·T·kv/(SP·V) kPa/kg,
/// γ4·udz kPa/kg].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerModel {
    /// Nominal γ: the initial estimate γ̂(0) and the fixed parameters of SMC.
    pub gamma_nominal: [f64; 5],
    /// Lower bounds of Ωγ. γ3min and γ4min must be > 0 (they divide).
    pub gamma_min: [f64; 5],
    /// Upper bounds of Ωγ.
    pub gamma_max: [f64; 5],
    /// Identified constant offset d of θ = b0/(s² + a1 s + a0)·Pv + d, deg. The model uses
    /// x1 − d wherever SPEC uses x1; the tracking error stays on the measured angle.
    pub offset_deg: f64,
    /// Valve dead zone udz (duty below which no flow is modelled).
    pub udz: f64,
    /// Minimum duty that opens the valve at all (SPEC §2.4), ≥ udz.
    pub u_min: f64,
    /// Duty above which the valve is open all the time.
    pub u_sat: f64,
    /// Effective orifice area Cf·Av of the charging valve, m².
    pub charge_cf_av_m2: f64,
    /// Effective orifice area Cf·Av of the exhaust valve, m².
    pub exhaust_cf_av_m2: f64,
    /// Air temperature used in Eq. 6, K.
    pub temperature_k: f64,
}

impl ControllerModel {
    /// γM = γmax − γmin, the width of Ωγ (SPEC §7.4).
    pub fn gamma_range(&self) -> [f64; 5] {
        let mut r = [0.0; 5];
        for j in 0..5 {
            r[j] = self.gamma_max[j] - self.gamma_min[j];
        }
        r
    }
}

impl Validate for ControllerModel {
    fn validate(&self) -> Result<(), Invalid> {
        for j in 0..5 {
            let field = format!("gamma_nominal[{j}]");
            finite(&field, self.gamma_nominal[j])?;
            bounds_contain(
                &format!("gamma_min[{j}], gamma_max[{j}]"),
                self.gamma_min[j],
                self.gamma_nominal[j],
                self.gamma_max[j],
            )?;
            non_negative(&format!("gamma_min[{j}]"), self.gamma_min[j])?;
        }
        // γ3 and γ4 divide in the control law: their lower bounds must be strictly positive.
        positive("gamma_min[2]", self.gamma_min[2])?;
        positive("gamma_min[3]", self.gamma_min[3])?;
        finite("offset_deg", self.offset_deg)?;
        in_range("udz", self.udz, 0.0, 0.99)?;
        in_range("u_min", self.u_min, self.udz, 1.0)?;
        in_range("u_sat", self.u_sat, self.u_min, 1.0)?;
        positive("charge_cf_av_m2", self.charge_cf_av_m2)?;
        positive("exhaust_cf_av_m2", self.exhaust_cf_av_m2)?;
        positive("temperature_k", self.temperature_k)?;
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use frsba_physics::{R_AIR, SP};

    /// γ4 = R·T/(SP·V) for V = 60 mL, T = 293.15 K (kv = 1): the testbed's truth.
    pub(crate) fn gamma4_truth() -> f64 {
        R_AIR * 293.15 / (SP * 60e-6)
    }

    /// A model with the truth as nominal and SPEC §3's a-priori bounds.
    pub(crate) fn a_priori_model() -> ControllerModel {
        let g4 = gamma4_truth();
        ControllerModel {
            gamma_nominal: [400.0, 28.0, 360.0, g4, g4 * 0.09],
            gamma_min: [280.0, 19.6, 252.0, 0.6 * g4, 0.6 * g4 * 0.05],
            gamma_max: [520.0, 36.4, 468.0, 1.4 * g4, 1.4 * g4 * 0.30],
            offset_deg: 0.0,
            udz: 0.09,
            u_min: 0.18,
            u_sat: 0.91,
            charge_cf_av_m2: 3.5e-7,
            exhaust_cf_av_m2: 3.5e-7,
            temperature_k: 293.15,
        }
    }

    #[test]
    fn gamma4_of_the_default_plant_is_about_1_4e6() {
        // 287 · 293.15 / (1000 · 6e-5) = 1.40224e6 kPa/kg (SPEC §3 table: ≈ 1.4e6).
        assert!((gamma4_truth() - 1.402_234e6).abs() < 10.0);
    }

    #[test]
    fn a_priori_model_is_valid_and_range_is_max_minus_min() {
        let m = a_priori_model();
        m.validate().unwrap();
        let r = m.gamma_range();
        assert!((r[0] - 240.0).abs() < 1e-12);
        assert!((r[1] - 16.8).abs() < 1e-12);
        assert!((r[2] - 216.0).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_bad_field() {
        let mut m = a_priori_model();
        m.gamma_min[2] = 0.0;
        m.gamma_nominal[2] = 0.0;
        assert_eq!(m.validate().unwrap_err().field, "gamma_min[2]");

        let mut m = a_priori_model();
        m.gamma_nominal[0] = 600.0;
        let err = m.validate().unwrap_err();
        assert_eq!(err.field, "gamma_min[0], gamma_max[0]");

        let mut m = a_priori_model();
        m.u_min = 0.05;
        assert_eq!(m.validate().unwrap_err().field, "u_min");

        let mut m = a_priori_model();
        m.exhaust_cf_av_m2 = -1.0;
        assert_eq!(m.validate().unwrap_err().field, "exhaust_cf_av_m2");
    }
}

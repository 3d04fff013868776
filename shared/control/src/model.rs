//! What the controller knows of the plant.
//!
//! The identification writes a model file (SPEC §5); the lead converts it to a
//! [`ControllerModel`]. The controller never sees the truth: it works with a nominal γ, the
//! parameter set Ωγ = {γmin ≤ γ ≤ γmax} and the valves as the bench measured them. Keeping
//! this a plain struct (not the identification's file type) keeps the controller crate
//! independent of the identification crate.
//!
//! **Only identified quantities.** The paper writes Ṗv = γ4·f·u − γ5·f with f the mass flow
//! Cf·Av·φ(Ps, P, T) through the open valve and γ4 = R·T·kv/(Sp·V). From pressure, a bench
//! identifies neither Cf·Av nor V, only κ = R·T·Cf·Av/(Sp·V) of each valve (and kv, udz). So
//! here f is the valve's full-open *pressure rate* κ̂·φ(Ps, P, T) (kPa/s, κ̂ the valve's
//! nominal κ) and γ4 = kv·κ/κ̂ (≈ kv, dimensionless), γ5 = γ4·udz: the products γ4·f, γ5·f —
//! all the law uses, with its f_min floor in the same kPa/s — are the paper's exactly, and
//! κ's uncertainty (volume, pressure) is in γ4's bounds. With κ̂ = R·T·Cf·Av/(Sp·V) of the
//! truth the duties equal those of the Cf·Av/V form (test
//! `valve::tests::lumped_gains_give_the_duties_of_the_cf_av_and_volume_form`).

use frsba_config::{Invalid, Validate, bounds_contain, finite, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

/// The plant model of SPEC Eqs. 9–10 as the controller uses it (module docs).
///
/// γ = [γ1, γ2, γ3, γ4, γ5] = [a0 s⁻², a1 s⁻¹, b0 deg/(kPa·s²), kv·κ/κ̂, γ4·udz]; γ4 and γ5
/// are dimensionless, f is in kPa/s.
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
    /// κ̂ = R·T·Cf·Av/(Sp·V) of the charging valve as the bench measured it, kPa·m²/kg:
    /// f = κ̂·φ(Ps, P, T) while charging.
    pub charge_kappa_kpa_m2_kg: f64,
    /// κ̂ of the exhaust valve, kPa·m²/kg: f = −κ̂·φ(P, Pa, T) while exhausting.
    pub exhaust_kappa_kpa_m2_kg: f64,
    /// Air temperature φ is evaluated at, K (the bench's, so κ̂·φ is what it measured).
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

impl ControllerModel {
    /// γj's nominal finite and inside [γj min, γj max], γj min ≥ 0.
    fn validate_gamma(&self, j: usize) -> Result<(), Invalid> {
        finite(&format!("gamma_nominal[{j}]"), self.gamma_nominal[j])?;
        bounds_contain(
            &format!("gamma_min[{j}], gamma_max[{j}]"),
            self.gamma_min[j],
            self.gamma_nominal[j],
            self.gamma_max[j],
        )?;
        non_negative(&format!("gamma_min[{j}]"), self.gamma_min[j])
    }

    /// What the inner pressure loop uses: γ4, γ5 and their bounds, the dead zone, the minimum
    /// pulse, saturation, κ̂ and T. The a-priori model of the identification has no γ1..γ3
    /// yet (the loop's regressor has zeros there, so it never reads them).
    pub fn validate_pneumatic(&self) -> Result<(), Invalid> {
        for j in 3..5 {
            self.validate_gamma(j)?;
        }
        for j in 0..3 {
            finite(&format!("gamma_min[{j}]"), self.gamma_min[j])?;
            finite(&format!("gamma_max[{j}]"), self.gamma_max[j])?;
        }
        // γ4 divides in the law: its lower bound must be strictly positive.
        positive("gamma_min[3]", self.gamma_min[3])?;
        in_range("udz", self.udz, 0.0, 0.99)?;
        in_range("u_min", self.u_min, self.udz, 1.0)?;
        in_range("u_sat", self.u_sat, self.u_min, 1.0)?;
        positive("charge_kappa_kpa_m2_kg", self.charge_kappa_kpa_m2_kg)?;
        positive("exhaust_kappa_kpa_m2_kg", self.exhaust_kappa_kpa_m2_kg)?;
        positive("temperature_k", self.temperature_k)?;
        Ok(())
    }
}

impl Validate for ControllerModel {
    fn validate(&self) -> Result<(), Invalid> {
        for j in 0..5 {
            self.validate_gamma(j)?;
        }
        // γ3 and γ4 divide in the control law: their lower bounds must be strictly positive.
        positive("gamma_min[2]", self.gamma_min[2])?;
        positive("gamma_min[3]", self.gamma_min[3])?;
        finite("offset_deg", self.offset_deg)?;
        self.validate_pneumatic()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use frsba_physics::{R_AIR, SP};

    /// R·T/(Sp·V) for V = 60 mL, T = 293.15 K: the paper's γ4 per unit kv, kPa/kg.
    pub(crate) fn rt_over_spv() -> f64 {
        R_AIR * 293.15 / (SP * 60e-6)
    }

    /// κ = R·T·Cf·Av/(Sp·V) of the testbed's valves (Cf·Av = 3.5e-7 m²), kPa·m²/kg.
    pub(crate) fn kappa_truth() -> f64 {
        rt_over_spv() * 3.5e-7
    }

    /// γ4 = kv·κ/κ̂ of the testbed's truth (kv = 1, κ̂ = κ).
    pub(crate) fn gamma4_truth() -> f64 {
        1.0
    }

    /// A model with the truth as nominal and SPEC §3's a-priori bounds (γ4 ×[0.6, 1.4], udz in
    /// [0.05, 0.30]).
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
            charge_kappa_kpa_m2_kg: kappa_truth(),
            exhaust_kappa_kpa_m2_kg: kappa_truth(),
            temperature_k: 293.15,
        }
    }

    #[test]
    fn kappa_of_the_default_plant_is_the_papers_gamma4_times_cf_av() {
        // 287 · 293.15 / (1000 · 6e-5) = 1.40224e6 kPa/kg (SPEC §3 table: γ4 ≈ 1.4e6), times
        // 3.5e-7 m²: κ = 0.490782 kPa·m²/kg.
        assert!((rt_over_spv() - 1.402_234e6).abs() < 10.0);
        assert!((kappa_truth() - 0.490_782).abs() < 1e-6);
    }

    #[test]
    fn the_pressure_loops_model_needs_no_gamma_1_to_3() {
        let mut m = a_priori_model();
        m.gamma_nominal[..3].fill(0.0);
        m.gamma_min[..3].fill(0.0);
        m.gamma_max[..3].fill(0.0);
        m.validate_pneumatic().unwrap();
        assert_eq!(m.validate().unwrap_err().field, "gamma_min[2]");
        m.gamma_max[1] = f64::NAN;
        assert_eq!(m.validate_pneumatic().unwrap_err().field, "gamma_max[1]");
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
        m.exhaust_kappa_kpa_m2_kg = -1.0;
        assert_eq!(m.validate().unwrap_err().field, "exhaust_kappa_kpa_m2_kg");
    }
}

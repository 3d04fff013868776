//! The valve side of the control law: the flow term f of Eq. 10 and the minimum-pulse rule.
//!
//! f is the mass flow through the *fully open* active valve (Eq. 6), signed: positive while
//! charging, negative while exhausting. It vanishes as the chamber approaches the supply
//! (charging) or the atmosphere (exhausting), and the control law divides by it, so wherever it
//! divides the controller uses `|f| ≥ f_min` with the sign of the mode (SPEC §2.5).
//!
//! The minimum-pulse rule (SPEC §2.4): the averaged valve law v = kv(u − udz) is only true above
//! u_min; a duty commanded in [udz, u_min) never opens the valve (a pulse shorter than the
//! opening delay) and the error would stall, so such a duty is raised to u_min; a duty below
//! udz asks for no flow at all and becomes 0.

use frsba_physics::{PA_PA, abs_pa_from_gauge_kpa, qme};

use crate::Mode;
use crate::model::ControllerModel;

/// Signed flow f (kg/s) through the fully open valve of `mode` (0 for Hold), unclamped.
pub fn flow_kg_s(mode: Mode, pressure_kpa: f64, supply_kpa: f64, model: &ControllerModel) -> f64 {
    let chamber_pa = abs_pa_from_gauge_kpa(pressure_kpa);
    match mode {
        Mode::Charge => qme(
            abs_pa_from_gauge_kpa(supply_kpa),
            chamber_pa,
            model.charge_cf_av_m2,
            model.temperature_k,
        ),
        Mode::Exhaust => -qme(
            chamber_pa,
            PA_PA,
            model.exhaust_cf_av_m2,
            model.temperature_k,
        ),
        Mode::Hold => 0.0,
    }
}

/// `f` with its magnitude raised to at least `f_min_kg_s`, keeping the sign of `mode`
/// (+ charging, − exhausting). Used wherever the law divides by f.
pub fn clamp_flow(f_kg_s: f64, mode: Mode, f_min_kg_s: f64) -> f64 {
    let magnitude = if f_kg_s.is_finite() {
        f_kg_s.abs().max(f_min_kg_s)
    } else {
        f_min_kg_s
    };
    match mode {
        Mode::Exhaust => -magnitude,
        Mode::Charge | Mode::Hold => magnitude,
    }
}

/// The minimum-pulse rule: a duty in [udz, u_min) becomes u_min, a duty below udz becomes 0,
/// anything else is unchanged. `duty` is expected already clamped to [0, 1].
#[inline]
pub fn min_pulse(duty: f64, udz: f64, u_min: f64) -> f64 {
    if duty < udz {
        0.0
    } else if duty < u_min {
        u_min
    } else {
        duty
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::a_priori_model;

    #[test]
    fn flow_sign_follows_the_mode_and_matches_eq6() {
        let m = a_priori_model();
        // Charging from a 250 kPa supply into 0 kPa gauge: choked, 2.9028e-4 kg/s (frsba-physics
        // hand computation).
        let fc = flow_kg_s(Mode::Charge, 0.0, 250.0, &m);
        assert!((fc - 2.902_8e-4).abs() < 1e-8, "{fc}");
        // Exhausting 90 kPa gauge to atmosphere: Pd/Pu = 101325/191325 = 0.5296 (just subsonic),
        // within 1e-5 relative of the choked value 3.5e-7·0.0404184·191325/√293.15 = 1.58074e-4.
        let fe = flow_kg_s(Mode::Exhaust, 90.0, 250.0, &m);
        assert!(fe < 0.0);
        assert!((fe + 1.580_74e-4).abs() / 1.580_74e-4 < 1e-4, "{fe}");
        assert_eq!(flow_kg_s(Mode::Hold, 50.0, 250.0, &m), 0.0);
        // Chamber at supply: no charging flow; chamber at atmosphere: no exhaust flow.
        assert_eq!(flow_kg_s(Mode::Charge, 250.0, 250.0, &m), 0.0);
        assert_eq!(flow_kg_s(Mode::Exhaust, 0.0, 250.0, &m), 0.0);
    }

    #[test]
    fn clamp_keeps_the_sign_of_the_mode() {
        assert_eq!(clamp_flow(0.0, Mode::Charge, 1e-7), 1e-7);
        assert_eq!(clamp_flow(0.0, Mode::Exhaust, 1e-7), -1e-7);
        assert_eq!(clamp_flow(-3e-4, Mode::Exhaust, 1e-7), -3e-4);
        assert_eq!(clamp_flow(2e-4, Mode::Charge, 1e-7), 2e-4);
        assert_eq!(clamp_flow(f64::NAN, Mode::Charge, 1e-7), 1e-7);
    }

    #[test]
    fn min_pulse_rule() {
        let (udz, u_min) = (0.09, 0.2);
        assert_eq!(min_pulse(0.0, udz, u_min), 0.0);
        assert_eq!(min_pulse(0.089, udz, u_min), 0.0);
        assert_eq!(min_pulse(0.09, udz, u_min), 0.2);
        assert_eq!(min_pulse(0.19, udz, u_min), 0.2);
        assert_eq!(min_pulse(0.2, udz, u_min), 0.2);
        assert_eq!(min_pulse(0.55, udz, u_min), 0.55);
        assert_eq!(min_pulse(1.0, udz, u_min), 1.0);
    }
}

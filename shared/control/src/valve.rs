//! The valve side of the control law: the flow term f of Eq. 10 and the minimum-pulse rule.
//!
//! f is the rate at which the *fully open* active valve would move the chamber pressure,
//! κ̂·φ(Ps, P, T) in kPa/s (φ: Eq. 6's mass flow per unit Cf·Av; κ̂ = R·T·Cf·Av/(Sp·V) the
//! valve's lumped gain as the bench measured it; `model.rs` says why this form), signed:
//! positive while charging, negative while exhausting. It vanishes as the chamber approaches
//! the supply (charging) or the atmosphere (exhausting), and the control law divides by it, so
//! wherever it divides the controller uses `|f| ≥ f_min` with the sign of the mode (SPEC §2.5).
//!
//! The minimum-pulse rule (SPEC §2.4): the averaged valve law v = kv(u − udz) is only true above
//! u_min; a duty commanded in [udz, u_min) never opens the valve (a pulse shorter than the
//! opening delay) and the error would stall, so such a duty is raised to u_min; a duty below
//! udz asks for no flow at all and becomes 0.

use frsba_physics::{PA_PA, abs_pa_from_gauge_kpa, qme};

use crate::Mode;
use crate::model::ControllerModel;

/// Signed flow term f (kPa/s): the pressure rate of the fully open valve of `mode` at the
/// measured chamber and supply pressures (0 for Hold), unclamped.
pub fn full_open_rate_kpa_s(
    mode: Mode,
    pressure_kpa: f64,
    supply_kpa: f64,
    model: &ControllerModel,
) -> f64 {
    let chamber_pa = abs_pa_from_gauge_kpa(pressure_kpa);
    match mode {
        Mode::Charge => {
            model.charge_kappa_kpa_m2_kg
                * qme(
                    abs_pa_from_gauge_kpa(supply_kpa),
                    chamber_pa,
                    1.0,
                    model.temperature_k,
                )
        }
        Mode::Exhaust => {
            -model.exhaust_kappa_kpa_m2_kg * qme(chamber_pa, PA_PA, 1.0, model.temperature_k)
        }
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
    use crate::arc::{StepTwoGains, duty_law};
    use crate::model::tests::{a_priori_model, kappa_truth, rt_over_spv};

    #[test]
    fn flow_sign_follows_the_mode_and_matches_eq6() {
        let m = a_priori_model();
        let g = rt_over_spv();
        // Charging from a 250 kPa supply into 0 kPa gauge: choked, 2.9028e-4 kg/s (frsba-physics
        // hand computation) through 3.5e-7 m², i.e. 1.40223e6·2.9028e-4 = 407.04 kPa/s.
        let fc = full_open_rate_kpa_s(Mode::Charge, 0.0, 250.0, &m);
        assert!((fc - g * 2.902_8e-4).abs() < 1e-8 * g, "{fc}");
        // Exhausting 90 kPa gauge to atmosphere: Pd/Pu = 101325/191325 = 0.5296 (just subsonic),
        // within 1e-5 relative of the choked value 3.5e-7·0.0404184·191325/√293.15 = 1.58074e-4
        // kg/s, 221.66 kPa/s.
        let fe = full_open_rate_kpa_s(Mode::Exhaust, 90.0, 250.0, &m);
        assert!(fe < 0.0);
        assert!(
            (fe + g * 1.580_74e-4).abs() / (g * 1.580_74e-4) < 1e-4,
            "{fe}"
        );
        assert_eq!(full_open_rate_kpa_s(Mode::Hold, 50.0, 250.0, &m), 0.0);
        // Chamber at supply: no charging flow; chamber at atmosphere: no exhaust flow.
        assert_eq!(full_open_rate_kpa_s(Mode::Charge, 250.0, 250.0, &m), 0.0);
        assert_eq!(full_open_rate_kpa_s(Mode::Exhaust, 0.0, 250.0, &m), 0.0);
    }

    /// The re-expression changes nothing the law computes: the paper's form (f = Cf·Av·φ kg/s,
    /// γ4 = R·T·kv/(Sp·V) kPa/kg, Ωγ4 around it, f_min 1e-7 kg/s) and this one (f = κ·φ kPa/s,
    /// γ4 = kv, the same Ωγ4 relative to it, f_min 1e-7·R·T/(Sp·V) kPa/s) give the same duty at
    /// every state, mode and valve, to rounding.
    #[test]
    fn lumped_gains_give_the_duties_of_the_cf_av_and_volume_form() {
        let lumped = a_priori_model();
        let g = rt_over_spv();
        let cf_av = kappa_truth() / g;
        // The paper's parameters: γ4, γ5 and their bounds times R·T/(Sp·V).
        let mut paper = lumped.clone();
        for j in 3..5 {
            paper.gamma_nominal[j] *= g;
            paper.gamma_min[j] *= g;
            paper.gamma_max[j] *= g;
        }
        let gains = StepTwoGains {
            k2: 10.0,
            eps2: 1e7,
            delta2: 1.0,
        };
        let (f_min_kg_s, f_min_kpa_s) = (1e-7, 1e-7 * g);
        for mode in [Mode::Charge, Mode::Exhaust] {
            for pv in [0.0, 0.001, 12.0, 45.0, 90.0, 140.0, 249.99] {
                for (q, s2) in [(50.0, -2.0), (-30.0, 1.5), (0.0, 0.0), (400.0, -20.0)] {
                    let chamber = abs_pa_from_gauge_kpa(pv);
                    let mass = match mode {
                        Mode::Charge => qme(abs_pa_from_gauge_kpa(250.0), chamber, cf_av, 293.15),
                        _ => -qme(chamber, PA_PA, cf_av, 293.15),
                    };
                    let f_paper = clamp_flow(mass, mode, f_min_kg_s);
                    let f_lumped = clamp_flow(
                        full_open_rate_kpa_s(mode, pv, 250.0, &lumped),
                        mode,
                        f_min_kpa_s,
                    );
                    let phi = [0.3, -1.2, 0.8];
                    let a = duty_law(f_paper, q, s2, phi, &paper.gamma_nominal, &gains, &paper);
                    let b = duty_law(f_lumped, q, s2, phi, &lumped.gamma_nominal, &gains, &lumped);
                    let tol = 1e-9 * a.uid.abs().max(1.0);
                    assert!(
                        (a.uid - b.uid).abs() <= tol,
                        "{mode:?} at {pv} kPa, q {q}, S2 {s2}: {} vs {}",
                        a.uid,
                        b.uid
                    );
                    assert!((a.h2 - b.h2).abs() <= 1e-9 * a.h2);
                }
            }
        }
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

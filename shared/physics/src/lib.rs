//! Physical constants and the valve mass-flow law shared by the plant simulator (the truth)
//! and the controllers (their model of it).
//!
//! Units follow SPEC.md: gauge pressure `pv` in kPa, absolute pressure in Pa
//! (`P = SP·pv + PA`), mass flow in kg/s, temperature in K.
#![cfg_attr(test, allow(clippy::unwrap_used))]

/// Specific gas constant of air, J/(kg·K).
pub const R_AIR: f64 = 287.0;
/// Ratio of specific heats of air.
pub const KAPPA: f64 = 1.4;
/// Pressure scale: kPa gauge → Pa.
pub const SP: f64 = 1000.0;
/// Atmospheric pressure, Pa.
pub const PA_PA: f64 = 101_325.0;

/// Critical pressure ratio `(2/(κ+1))^(κ/(κ−1))` = 0.528282 for κ = 1.4. The paper writes 0.528;
/// the exact value makes the two branches of Eq. 6 meet continuously.
pub const CRITICAL_RATIO: f64 = 0.528_281_787_717_174_2;
/// Choked-flow coefficient `C1 = √(κ/R · (2/(κ+1))^((κ+1)/(κ−1)))`, (s·√K)/m.
pub const C1: f64 = 0.040_418_419_894_072_81;
/// Subsonic-flow coefficient `C2 = √(2κ/(R(κ−1)))`, (s·√K)/m.
pub const C2: f64 = 0.156_173_761_888_606_07;

/// Absolute pressure in Pa from gauge pressure in kPa.
#[inline]
pub fn abs_pa_from_gauge_kpa(pv_kpa: f64) -> f64 {
    SP * pv_kpa + PA_PA
}

/// Mass flow through a fully open valve (Eq. 6), kg/s, from upstream `pu_pa` to downstream
/// `pd_pa` (absolute, Pa) through the effective area `cf_av_m2` at temperature `temp_k`.
/// Returns 0 when `pd_pa >= pu_pa` (the valves do not flow backwards in this model).
#[inline]
pub fn qme(pu_pa: f64, pd_pa: f64, cf_av_m2: f64, temp_k: f64) -> f64 {
    if pu_pa <= 0.0 || pd_pa >= pu_pa {
        return 0.0;
    }
    let ratio = pd_pa / pu_pa;
    let scale = cf_av_m2 * pu_pa / temp_k.sqrt();
    if ratio <= CRITICAL_RATIO {
        scale * C1
    } else {
        // 1/κ = 5/7 and (κ−1)/κ = 2/7: one root serves both powers.
        let q = ratio.powf(1.0 / 7.0);
        let q2 = q * q;
        let q5 = q2 * q2 * q;
        scale * C2 * q5 * (1.0 - q2).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constants_follow_from_kappa_and_r() {
        let k = KAPPA;
        let c1 = (k / R_AIR * (2.0 / (k + 1.0)).powf((k + 1.0) / (k - 1.0))).sqrt();
        let c2 = (2.0 * k / (R_AIR * (k - 1.0))).sqrt();
        let crit = (2.0 / (k + 1.0)).powf(k / (k - 1.0));
        assert!((c1 - C1).abs() < 1e-15);
        assert!((c2 - C2).abs() < 1e-15);
        assert!((crit - CRITICAL_RATIO).abs() < 1e-15);
        // The values SPEC.md quotes.
        assert!((C1 - 0.040418).abs() < 5e-7);
        assert!((C2 - 0.156174).abs() < 5e-7);
    }

    #[test]
    fn choked_flow_matches_hand_computation() {
        // Ps = 250 kPa gauge into atmosphere-ish chamber: choked.
        // Cf·Av = 3.5e-7 m², T = 293.15 K: 3.5e-7 · 0.0404184 · 351325 / √293.15 = 2.9028e-4 kg/s.
        let q = qme(351_325.0, 101_325.0, 3.5e-7, 293.15);
        assert!((q - 2.902_8e-4).abs() < 1e-8, "{q}");
    }

    #[test]
    fn subsonic_flow_matches_hand_computation() {
        // Pu = 200 kPa abs, Pd = 150 kPa abs, r = 0.75.
        // r^(5/7) = 0.814190, r^(2/7) = 0.921032, √(1 − 0.921032) = 0.281013.
        // 1e-6 · 200000 / √300 · 0.156174 · 0.814190 · 0.281013 = 4.1247e-4.
        let q = qme(200_000.0, 150_000.0, 1e-6, 300.0);
        assert!((q - 4.1247e-4).abs() < 1e-8, "{q}");
    }

    #[test]
    fn continuous_at_the_critical_ratio() {
        let pu = 351_325.0;
        let below = qme(pu, pu * (CRITICAL_RATIO - 1e-12), 3.5e-7, 293.15);
        let above = qme(pu, pu * (CRITICAL_RATIO + 1e-12), 3.5e-7, 293.15);
        assert!((below - above).abs() / below < 1e-9, "{below} vs {above}");
        // At the paper's rounded 0.528 the subsonic branch is within 1e-6 relative of choked.
        let at_paper = qme(pu, pu * 0.528, 3.5e-7, 293.15);
        assert!((at_paper - below).abs() / below < 1e-6);
    }

    #[test]
    fn no_reverse_flow_and_monotone_in_downstream_pressure() {
        assert_eq!(qme(100_000.0, 100_000.0, 1e-6, 293.15), 0.0);
        assert_eq!(qme(100_000.0, 120_000.0, 1e-6, 293.15), 0.0);
        let mut last = f64::INFINITY;
        for i in 0..=100 {
            let pd = 101_325.0 + 2500.0 * f64::from(i);
            let q = qme(351_325.0, pd, 3.5e-7, 293.15);
            assert!(q <= last + 1e-18);
            last = q;
        }
    }
}

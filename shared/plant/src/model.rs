//! The truth model's right-hand side (SPEC §3) and one RK4 step.
//!
//! State x = [θ (deg), θ̇ (deg/s), Pv (kPa gauge), h, z (deg), m1, m2 (kg)]:
//! ```text
//! θ̈  = −a0·[θ + cs((θ−θc)² − θc²)/90] − a1·θ̇ + b0·Pv − a0·θh·h − a0·β(θ − z)
//! ḣ  = (θ̇ − |θ̇|·h)/θw          ż = (θ − z)/τ
//! V  = V0(1 + cv·θ/90)          dP/dt = (R·T·(Qm1 − Qm2) − P·dV/dt)/V,  Pv = (P − PA)/SP
//! Qm1 = Qme(Ps, P) if the charging valve is open, Qm2 = Qme(P, PA) if the exhaust valve is
//! ṁ1 = Qm1, ṁ2 = Qm2             (air passed by each valve, for consumption figures)
//! ```
//! each effect only when enabled (a disabled effect's term and state derivative are 0; its
//! state stays at 0). The valve positions are constant inside a segment, so the right-hand
//! side is smooth there except at θ̇ = 0 (the Dahl term) and the critical pressure ratio
//! (C¹): both are benign for RK4 at the default step (see the accuracy test in `plant`).
//! The supply ripple is the only explicit time dependence.
//!
//! `(θ − θc)² − θc²` is evaluated as `θ·(θ − 2θc)`: the same polynomial without cancellation.

use frsba_physics::{PA_PA, R_AIR, SP, qme};

use crate::config::PlantConfig;

/// Number of state variables.
pub const N_STATE: usize = 7;
/// Index of θ, deg.
pub const ANGLE: usize = 0;
/// Index of θ̇, deg/s.
pub const RATE: usize = 1;
/// Index of Pv, kPa gauge.
pub const PRESSURE: usize = 2;
/// Index of the Dahl state h (dimensionless, |h| ≤ 1).
pub const HYSTERESIS: usize = 3;
/// Index of the Maxwell branch state z, deg.
pub const MAXWELL: usize = 4;
/// Index of the mass passed by the charging valve, kg.
pub const MASS_CHARGE: usize = 5;
/// Index of the mass passed by the exhaust valve, kg.
pub const MASS_EXHAUST: usize = 6;

/// The state vector.
pub type StateVector = [f64; N_STATE];

/// Precomputed coefficients of the truth model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthModel {
    a0: f64,
    a1: f64,
    b0: f64,
    /// cs/90 (0 when stiffening is off).
    stiff_per_deg: f64,
    /// 2·θc.
    two_theta_c: f64,
    /// a0·θh (0 when hysteresis is off).
    hyst_force: f64,
    /// 1/θw (0 when hysteresis is off).
    hyst_rate: f64,
    /// a0·β (0 when the Maxwell branch is off).
    maxwell_force: f64,
    /// 1/τ (0 when the Maxwell branch is off).
    maxwell_rate: f64,
    /// V0, m³.
    v0_m3: f64,
    /// V0·cv/90, m³/deg (0 when volume growth is off).
    dv_per_deg_m3: f64,
    /// R·T, J/kg.
    rt: f64,
    temperature_k: f64,
    cf_av_m2: [f64; 2],
    supply_kpa: f64,
    ripple_kpa: f64,
    ripple_rad_s: f64,
}

impl TruthModel {
    /// Coefficients from a (validated) configuration.
    pub fn new(config: &PlantConfig) -> Self {
        let a = &config.actuator;
        let (stiff_per_deg, two_theta_c) = if a.stiffening.enabled {
            (a.stiffening.cs / 90.0, 2.0 * a.stiffening.theta_c_deg)
        } else {
            (0.0, 0.0)
        };
        let (hyst_force, hyst_rate) = if a.hysteresis.enabled {
            (
                a.a0 * a.hysteresis.theta_h_deg,
                1.0 / a.hysteresis.theta_w_deg,
            )
        } else {
            (0.0, 0.0)
        };
        let (maxwell_force, maxwell_rate) = if a.viscoelastic.enabled {
            (a.a0 * a.viscoelastic.beta, 1.0 / a.viscoelastic.tau_s)
        } else {
            (0.0, 0.0)
        };
        let v0_m3 = config.chamber.volume_ml * 1e-6;
        let dv_per_deg_m3 = if config.chamber.volume_growth.enabled {
            v0_m3 * config.chamber.volume_growth.cv / 90.0
        } else {
            0.0
        };
        let ripple_kpa = if config.noise.enabled {
            config.supply.ripple_kpa
        } else {
            0.0
        };
        Self {
            a0: a.a0,
            a1: a.a1,
            b0: a.b0,
            stiff_per_deg,
            two_theta_c,
            hyst_force,
            hyst_rate,
            maxwell_force,
            maxwell_rate,
            v0_m3,
            dv_per_deg_m3,
            rt: R_AIR * config.chamber.temperature_k,
            temperature_k: config.chamber.temperature_k,
            cf_av_m2: [
                config.valves.charge_cf_av_m2,
                config.valves.exhaust_cf_av_m2,
            ],
            supply_kpa: config.supply.pressure_kpa,
            ripple_kpa,
            ripple_rad_s: 2.0 * std::f64::consts::PI * config.supply.ripple_hz,
        }
    }

    /// Supply pressure at `t_s`, kPa gauge.
    #[inline]
    pub fn supply_kpa(&self, t_s: f64) -> f64 {
        if self.ripple_kpa == 0.0 {
            self.supply_kpa
        } else {
            self.supply_kpa + self.ripple_kpa * (self.ripple_rad_s * t_s).sin()
        }
    }

    /// Mass flows [charging in, exhaust out], kg/s, at chamber pressure `pv_kpa` and supply
    /// `supply_kpa` with the given valve positions.
    #[inline]
    pub fn mass_flows(&self, pv_kpa: f64, supply_kpa: f64, open: [bool; 2]) -> [f64; 2] {
        let p_abs = SP * pv_kpa + PA_PA;
        let q1 = if open[0] {
            qme(
                SP * supply_kpa + PA_PA,
                p_abs,
                self.cf_av_m2[0],
                self.temperature_k,
            )
        } else {
            0.0
        };
        let q2 = if open[1] {
            qme(p_abs, PA_PA, self.cf_av_m2[1], self.temperature_k)
        } else {
            0.0
        };
        [q1, q2]
    }

    /// Chamber volume at angle `angle_deg`, m³.
    #[inline]
    pub fn volume_m3(&self, angle_deg: f64) -> f64 {
        self.v0_m3 + self.dv_per_deg_m3 * angle_deg
    }

    /// dx/dt at time `t_s` with the valve positions `open`.
    #[inline]
    pub fn derivatives(&self, t_s: f64, x: &StateVector, open: [bool; 2]) -> StateVector {
        let supply_kpa = if open[0] {
            self.supply_kpa(t_s)
        } else {
            self.supply_kpa
        };
        self.derivatives_at_supply(x, open, supply_kpa)
    }

    /// dx/dt with the supply pressure already evaluated (the only explicit time dependence).
    #[inline]
    fn derivatives_at_supply(
        &self,
        x: &StateVector,
        open: [bool; 2],
        supply_kpa: f64,
    ) -> StateVector {
        let theta = x[ANGLE];
        let omega = x[RATE];
        let pv = x[PRESSURE];
        let h = x[HYSTERESIS];
        let z = x[MAXWELL];

        let spring = theta + self.stiff_per_deg * theta * (theta - self.two_theta_c);
        let accel = -self.a0 * spring - self.a1 * omega + self.b0 * pv
            - self.hyst_force * h
            - self.maxwell_force * (theta - z);
        let dh = self.hyst_rate * (omega - omega.abs() * h);
        let dz = self.maxwell_rate * (theta - z);

        let [q1, q2] = if open[0] || open[1] {
            self.mass_flows(pv, supply_kpa, open)
        } else {
            [0.0, 0.0]
        };
        let p_abs = SP * pv + PA_PA;
        let volume = self.volume_m3(theta);
        let dvolume = self.dv_per_deg_m3 * omega;
        let dp_abs = (self.rt * (q1 - q2) - p_abs * dvolume) / volume;

        [omega, accel, dp_abs / SP, dh, dz, q1, q2]
    }

    /// One classical RK4 step of length `h_s` from `(t_s, x)`.
    #[inline]
    pub fn rk4_step(&self, t_s: f64, x: &StateVector, h_s: f64, open: [bool; 2]) -> StateVector {
        let half = 0.5 * h_s;
        // The supply is needed only through an open charging valve; k2 and k3 share t + h/2.
        let (s0, s_half, s1) = if open[0] {
            (
                self.supply_kpa(t_s),
                self.supply_kpa(t_s + half),
                self.supply_kpa(t_s + h_s),
            )
        } else {
            (self.supply_kpa, self.supply_kpa, self.supply_kpa)
        };
        let k1 = self.derivatives_at_supply(x, open, s0);
        let k2 = self.derivatives_at_supply(&axpy(x, half, &k1), open, s_half);
        let k3 = self.derivatives_at_supply(&axpy(x, half, &k2), open, s_half);
        let k4 = self.derivatives_at_supply(&axpy(x, h_s, &k3), open, s1);
        let sixth = h_s / 6.0;
        let mut out = *x;
        for i in 0..N_STATE {
            out[i] += sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        out
    }
}

#[inline]
fn axpy(x: &StateVector, a: f64, k: &StateVector) -> StateVector {
    let mut out = *x;
    for i in 0..N_STATE {
        out[i] += a * k[i];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_match_hand_computation() {
        let config = PlantConfig::default().without_noise();
        let m = TruthModel::new(&config);
        // θ = 40°, θ̇ = 20 deg/s, Pv = 50 kPa, h = 0.5, z = 38°, charging valve open.
        let x = [40.0, 20.0, 50.0, 0.5, 38.0, 0.0, 0.0];
        let d = m.derivatives(0.0, &x, [true, false]);
        // spring = 40 + 0.5·((40−35)² − 35²)/90 = 40 + 0.5·(25 − 1225)/90 = 33.3333
        // θ̈ = −400·33.3333 − 28·20 + 360·50 − 400·0.5·0.5 − 400·0.02·2
        //   = −13333.33 − 560 + 18000 − 100 − 16 = 3990.667
        assert!(
            (d[RATE] - 3_990.666_666_666_667).abs() < 1e-9,
            "{}",
            d[RATE]
        );
        assert_eq!(d[ANGLE], 20.0);
        // ḣ = (20 − 20·0.5)/1 = 10; ż = (40 − 38)/0.5 = 4.
        assert!((d[HYSTERESIS] - 10.0).abs() < 1e-12);
        assert!((d[MAXWELL] - 4.0).abs() < 1e-12);
        // Flow: Pu = 351325 Pa, Pd = 151325 Pa, r = 0.43073 < 0.528: choked,
        // q = 3.5e-7·0.0404184·351325/√293.15 = 2.9028e-4 kg/s.
        let q = 3.5e-7 * frsba_physics::C1 * 351_325.0 / 293.15f64.sqrt();
        assert!((d[MASS_CHARGE] - q).abs() < 1e-18);
        assert_eq!(d[MASS_EXHAUST], 0.0);
        // V = 60e-6·(1 + 0.1·40/90) = 62.6667e-6 m³; dV/dt = 60e-6·0.1·20/90 = 1.33333e-6 m³/s.
        // dP/dt = (287·293.15·q − 151325·1.33333e-6)/62.6667e-6 Pa/s.
        let v = 60e-6 * (1.0 + 0.1 * 40.0 / 90.0);
        let dv = 60e-6 * 0.1 * 20.0 / 90.0;
        let dp = (287.0 * 293.15 * q - 151_325.0 * dv) / v / 1000.0;
        assert!(
            (d[PRESSURE] - dp).abs() < 1e-9 * dp.abs(),
            "{} vs {dp}",
            d[PRESSURE]
        );
        // ≈ 1.3727e6·q·... : about 386 kPa/s charging minus the wall term.
        assert!((d[PRESSURE] - 386.4).abs() < 1.0, "{}", d[PRESSURE]);
    }

    #[test]
    fn linear_switches_reduce_to_the_papers_model() {
        let config = PlantConfig::default().linear().without_noise();
        let m = TruthModel::new(&config);
        let x = [40.0, 20.0, 50.0, 0.5, 38.0, 0.0, 0.0];
        let d = m.derivatives(3.0, &x, [false, true]);
        // θ̈ = −400·40 − 28·20 + 360·50 = 1440.
        assert!((d[RATE] - 1440.0).abs() < 1e-9);
        assert_eq!(d[HYSTERESIS], 0.0);
        assert_eq!(d[MAXWELL], 0.0);
        // Eq. 5 with constant V: Ṗv = −R·T·Qme(P, PA)/(SP·V).
        let q = frsba_physics::qme(151_325.0, 101_325.0, 3.5e-7, 293.15);
        let expected = -287.0 * 293.15 * q / (1000.0 * 60e-6);
        assert!((d[PRESSURE] - expected).abs() < 1e-9 * expected.abs());
        assert_eq!(d[MASS_EXHAUST], q);
    }

    #[test]
    fn ripple_only_with_noise_enabled() {
        let noisy = TruthModel::new(&PlantConfig::default());
        let quiet = TruthModel::new(&PlantConfig::default().without_noise());
        // 0.1 Hz: a quarter period at 2.5 s puts the ripple at its +1 kPa peak.
        assert!((noisy.supply_kpa(2.5) - 251.0).abs() < 1e-12);
        assert!((noisy.supply_kpa(7.5) - 249.0).abs() < 1e-12);
        assert_eq!(quiet.supply_kpa(2.5), 250.0);
    }

    #[test]
    fn rk4_is_fourth_order_on_a_smooth_segment() {
        // Halving the step divides the error of a 10 ms segment by ≈ 16.
        let m = TruthModel::new(&PlantConfig::default().without_noise());
        let x0 = [20.0, 5.0, 30.0, 0.3, 18.0, 0.0, 0.0];
        let run = |n: u32| {
            let h = 0.01 / f64::from(n);
            let mut x = x0;
            for i in 0..n {
                x = m.rk4_step(f64::from(i) * h, &x, h, [true, false]);
            }
            x
        };
        let reference = run(4096);
        let e1 = (run(8)[PRESSURE] - reference[PRESSURE]).abs();
        let e2 = (run(16)[PRESSURE] - reference[PRESSURE]).abs();
        let ratio = e1 / e2;
        assert!(ratio > 12.0 && ratio < 20.0, "{e1} {e2} {ratio}");
    }
}

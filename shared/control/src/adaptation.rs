//! What keeps ARC's adaptation from drifting (the `[arc.drift]` table), on top of the projection.
//!
//! Projection (Eqs. 12–13) keeps γ̂ inside Ωγ, but not away from its corners: on the nonlinear
//! actuator the linear model never fits exactly, the gradient τ never averages to zero, and
//! under poor excitation γ̂ wanders along the directions the trajectory does not excite (on T3,
//! γ̂1, γ̂2, γ̂3 sink together for minutes until the lower bounds hold them, and the error
//! doubles). Three classic remedies, each off at 0, any of them combinable:
//!
//! - **dead zone** on |S| = √(S1² + w2·S2²), the norm V2 = |S|²/2 is made of (deg/s): the
//!   gradient is taken with the error vector shrunk by `dead_zone_dps`, i.e. τ is scaled by
//!   κdz = max(0, 1 − dead_zone_dps/|S|): no adaptation while |S| is within the noise, a
//!   continuous onset above it;
//! - **σ-modification** (`sigma_per_s`) and **e-modification** (`e_mod_per_deg`): a leak
//!   of each γ̂j toward the identified nominal γ0j at the rate σ·s(δj) + σe·|S| (s⁻¹). With
//!   `sigma_switch_share` = M0 > 0 the σ-leak is the *switching* σ-modification (Ioannou and
//!   Tsakalis), per component: off while γ̂j is within M0 of γ0j, full from 2·M0 on, linear in
//!   between — δj = |γ̂j − γ0j|/(γmax,j − γmin,j), the deviation as a share of Ωγ's width,
//!   s(δ) = clamp(δ/M0 − 1, 0, 1); M0 = 0 leaks always (s = 1);
//! - **excitation gate**: the regressor φb = [−x1m, −x2, Pvda] of γ1..γ3 is averaged into
//!   R = E[φb φbᵀ] by a first-order filter with time constant `excitation_window_s`; the gate
//!   is open (κex = 1) while λmin of R's correlation matrix D⁻¹RD⁻¹ (dimensionless, in [0, 1])
//!   is at least `excitation_min`, shut (κex = 0) otherwise.
//!
//! One sample's step, for each component j with Γj > 0 (the others never move, so SMC stays
//! SMC):
//!
//! ```text
//! Δγ̂j = Ts·Γj·κdz·κex·τj − min(1, Ts·(σ·s(δj) + σe·|S|))·(γ̂j − γ0j)
//! γ̂ ← clamp(γ̂ + Δγ̂, γmin, γmax)                              (projection, unchanged)
//! ```
//!
//! The `min(1, …)` keeps a large |S| from pulling γ̂ past γ0. With every option 0 the step is
//! exactly the plain Ts·Γ·τ, bit for bit. Everything here is a pure function of its arguments
//! or a fixed-size state (no allocation per step); measured choices in docs/tuning.md §4.

use frsba_config::{Invalid, Validate, in_range, non_negative};
use serde::{Deserialize, Serialize};

/// The `[arc.drift]` table. Every field 0 = that remedy off; all 0 = plain projected gradient.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriftConfig {
    /// Dead zone on |S| = √(S1² + w2·S2²), deg/s.
    pub dead_zone_dps: f64,
    /// σ-modification: leak rate of γ̂ toward the nominal γ, s⁻¹.
    pub sigma_per_s: f64,
    /// Switching σ: the σ-leak of γ̂j is off while γ̂j stays within this share of Ωγ's width
    /// of its nominal, full from twice that on (0 = always on).
    pub sigma_switch_share: f64,
    /// e-modification: leak rate per unit of |S|, 1/deg (leak = e_mod_per_deg·|S| s⁻¹).
    pub e_mod_per_deg: f64,
    /// Time constant of the regressor's averaged outer product, s (0 = no excitation gate).
    pub excitation_window_s: f64,
    /// Smallest λmin of the regressor's correlation matrix that lets γ̂ adapt, in [0, 1].
    pub excitation_min: f64,
}

impl DriftConfig {
    /// True when the excitation gate is on.
    pub fn gates_on_excitation(&self) -> bool {
        self.excitation_window_s > 0.0
    }

    /// The share of the σ-leak at the deviation δ (module docs: s(δ)).
    pub fn sigma_share(&self, deviation: f64) -> f64 {
        if self.sigma_switch_share > 0.0 {
            (deviation / self.sigma_switch_share - 1.0).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// The scale of the gradient and the leak rates of one sample, from |S|, the excitation
    /// measure (ignored when the gate is off) and γ̂'s deviations δ from nominal
    /// ([`deviation`]; used by the switching σ only).
    pub fn gain(&self, s_norm_dps: f64, excitation: f64, deviation: &[f64; 5]) -> AdaptationGain {
        let dead_zone = if self.dead_zone_dps > 0.0 {
            if s_norm_dps > self.dead_zone_dps {
                1.0 - self.dead_zone_dps / s_norm_dps
            } else {
                0.0
            }
        } else {
            1.0
        };
        let gate = if !self.gates_on_excitation() || excitation >= self.excitation_min {
            1.0
        } else {
            0.0
        };
        let e_leak = if self.e_mod_per_deg > 0.0 {
            self.e_mod_per_deg * s_norm_dps
        } else {
            0.0
        };
        let mut leak_per_s = [e_leak; 5];
        if self.sigma_per_s > 0.0 {
            for (leak, &d) in leak_per_s.iter_mut().zip(deviation) {
                *leak += self.sigma_per_s * self.sigma_share(d);
            }
        }
        AdaptationGain {
            s_norm_dps,
            excitation,
            gain: dead_zone * gate,
            leak_per_s,
        }
    }
}

impl Validate for DriftConfig {
    fn validate(&self) -> Result<(), Invalid> {
        non_negative("dead_zone_dps", self.dead_zone_dps)?;
        non_negative("sigma_per_s", self.sigma_per_s)?;
        in_range("sigma_switch_share", self.sigma_switch_share, 0.0, 1.0)?;
        non_negative("e_mod_per_deg", self.e_mod_per_deg)?;
        non_negative("excitation_window_s", self.excitation_window_s)?;
        in_range("excitation_min", self.excitation_min, 0.0, 1.0)?;
        if self.excitation_min > 0.0 && !self.gates_on_excitation() {
            return Err(Invalid::new(
                "excitation_min",
                self.excitation_min,
                "needs excitation_window_s > 0 (the window the excitation is measured over)",
            ));
        }
        Ok(())
    }
}

/// What one sample's adaptation does, for the update and the trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptationGain {
    /// |S| = √(S1² + w2·S2²), deg/s.
    pub s_norm_dps: f64,
    /// λmin of the regressor's correlation matrix (1 when no gate measures it).
    pub excitation: f64,
    /// κ = κdz·κex ∈ [0, 1], the share of the gradient step taken.
    pub gain: f64,
    /// σ·s(δj) + σe·|S| per component, s⁻¹.
    pub leak_per_s: [f64; 5],
}

impl AdaptationGain {
    /// The plain projected gradient: the whole step, no leak.
    pub const PLAIN: Self = Self {
        s_norm_dps: 0.0,
        excitation: 1.0,
        gain: 1.0,
        leak_per_s: [0.0; 5],
    };
}

/// δj = |γ̂j − γ0j|/(γmax,j − γmin,j): each component's deviation from nominal as a share of
/// Ωγ's width (0 where the width is 0: such a component cannot move).
pub fn deviation(
    gamma_hat: &[f64; 5],
    gamma_nominal: &[f64; 5],
    gamma_min: &[f64; 5],
    gamma_max: &[f64; 5],
) -> [f64; 5] {
    let mut d = [0.0; 5];
    for j in 0..5 {
        let width = gamma_max[j] - gamma_min[j];
        if width > 0.0 {
            d[j] = (gamma_hat[j] - gamma_nominal[j]).abs() / width;
        }
    }
    d
}

/// One sample's unprojected step Δγ̂ (module docs): only components with `rate[j] > 0` move.
pub fn adaptation_step(
    gamma_hat: &[f64; 5],
    gamma_nominal: &[f64; 5],
    tau: &[f64; 5],
    rate: &[f64; 5],
    gain: &AdaptationGain,
    sample_time_s: f64,
) -> [f64; 5] {
    let mut step = [0.0; 5];
    for j in 0..5 {
        if rate[j] > 0.0 {
            step[j] = sample_time_s * rate[j] * gain.gain * tau[j];
            let pull = (sample_time_s * gain.leak_per_s[j]).min(1.0);
            if pull > 0.0 {
                step[j] -= pull * (gamma_hat[j] - gamma_nominal[j]);
            }
        }
    }
    step
}

/// The excitation measure of the gate: R ← R + α(φφᵀ − R) with α = 1 − exp(−Ts/T), and
/// λmin(D⁻¹RD⁻¹), D = diag(√Rjj). Fixed-size state, no allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct ExcitationMonitor {
    alpha: f64,
    /// R's upper triangle: R00, R01, R02, R11, R12, R22.
    r: [f64; 6],
    last: f64,
}

impl ExcitationMonitor {
    /// A monitor averaging over `window_s` (≤ 0: off, reports 1).
    pub fn new(window_s: f64, sample_time_s: f64) -> Self {
        let alpha = if window_s > 0.0 {
            -(-sample_time_s / window_s).exp_m1()
        } else {
            0.0
        };
        Self {
            alpha,
            r: [0.0; 6],
            last: if window_s > 0.0 { 0.0 } else { 1.0 },
        }
    }

    /// Back to R = 0 (no excitation seen yet).
    pub fn reset(&mut self) {
        self.r = [0.0; 6];
        self.last = if self.alpha > 0.0 { 0.0 } else { 1.0 };
    }

    /// The latest measure.
    pub fn value(&self) -> f64 {
        self.last
    }

    /// Add one regressor sample and return the new measure. A non-finite sample is skipped.
    pub fn step(&mut self, phi: &[f64; 3]) -> f64 {
        if self.alpha == 0.0 {
            return self.last;
        }
        if !phi.iter().all(|v| v.is_finite()) {
            return self.last;
        }
        let outer = [
            phi[0] * phi[0],
            phi[0] * phi[1],
            phi[0] * phi[2],
            phi[1] * phi[1],
            phi[1] * phi[2],
            phi[2] * phi[2],
        ];
        for (r, o) in self.r.iter_mut().zip(outer) {
            *r += self.alpha * (o - *r);
        }
        self.last = correlation_min_eigenvalue(&self.r);
        self.last
    }
}

/// λmin of the correlation matrix of the symmetric positive semi-definite R (upper triangle
/// R00, R01, R02, R11, R12, R22); 0 when a diagonal entry is 0.
pub fn correlation_min_eigenvalue(r: &[f64; 6]) -> f64 {
    let d = [r[0], r[3], r[5]];
    if d.iter().any(|&v| v.is_nan() || v <= 0.0) {
        return 0.0;
    }
    let s = [d[0].sqrt(), d[1].sqrt(), d[2].sqrt()];
    let c01 = r[1] / (s[0] * s[1]);
    let c02 = r[2] / (s[0] * s[2]);
    let c12 = r[4] / (s[1] * s[2]);
    symmetric3_min_eigenvalue([1.0, c01, c02, 1.0, c12, 1.0]).clamp(0.0, 1.0)
}

/// Smallest eigenvalue of a symmetric 3×3 matrix (upper triangle a00, a01, a02, a11, a12, a22),
/// closed form (Smith 1961).
pub fn symmetric3_min_eigenvalue(a: [f64; 6]) -> f64 {
    let [a00, a01, a02, a11, a12, a22] = a;
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    if p1 == 0.0 {
        return a00.min(a11).min(a22);
    }
    let q = (a00 + a11 + a22) / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let (b00, b11, b22) = ((a00 - q) / p, (a11 - q) / p, (a22 - q) / p);
    let (b01, b02, b12) = (a01 / p, a02 / p, a12 / p);
    let det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
        + b02 * (b01 * b12 - b11 * b02);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::projection::project;
    use proptest::prelude::*;

    const NOMINAL: [f64; 5] = [400.0, 28.0, 360.0, 1e6, 9e4];
    const MIN: [f64; 5] = [280.0, 19.6, 252.0, 8.4e5, 4.2e4];
    const MAX: [f64; 5] = [520.0, 36.4, 468.0, 1.96e6, 5.9e5];
    const RATE: [f64; 5] = [0.05, 0.003, 0.05, 0.0, 0.0];
    const TS: f64 = 0.005;

    #[test]
    fn all_off_is_the_plain_gradient_bit_for_bit() {
        let g = [410.0, 27.0, 350.0, 1.1e6, 8e4];
        let tau = [123.4, -5.6, 7.8e3, 9.9, -1.0];
        let off = DriftConfig::default().gain(3.7, 0.2, &[0.0; 5]);
        assert_eq!(
            off,
            AdaptationGain {
                s_norm_dps: 3.7,
                excitation: 0.2,
                ..AdaptationGain::PLAIN
            }
        );
        let step = adaptation_step(&g, &NOMINAL, &tau, &RATE, &off, TS);
        for j in 0..5 {
            if RATE[j] > 0.0 {
                let plain = TS * RATE[j] * tau[j];
                assert_eq!(step[j].to_bits(), plain.to_bits(), "component {j}");
            } else {
                // The plain law's ±0 step: the same γ̂ after the projection.
                assert_eq!(step[j], 0.0, "component {j}");
            }
        }
    }

    #[test]
    fn the_dead_zone_freezes_small_errors_and_shrinks_the_error_above_it() {
        let dz = DriftConfig {
            dead_zone_dps: 2.0,
            ..DriftConfig::default()
        };
        let tau = [1e3, 1e2, -1e3, 0.0, 0.0];
        let g = [450.0, 30.0, 300.0, 1e6, 9e4];
        for s in [0.0, 0.5, 1.999, 2.0] {
            let k = dz.gain(s, 1.0, &[0.0; 5]);
            assert_eq!(k.gain, 0.0, "|S| = {s}");
            assert_eq!(adaptation_step(&g, &NOMINAL, &tau, &RATE, &k, TS), [0.0; 5]);
        }
        // Above: the step of an error vector shrunk by the dead zone, |S| − 2 of |S| = 8.
        let k = dz.gain(8.0, 1.0, &[0.0; 5]);
        assert!((k.gain - 0.75).abs() < 1e-15);
        let step = adaptation_step(&g, &NOMINAL, &tau, &RATE, &k, TS);
        assert!((step[0] - TS * 0.05 * 0.75 * 1e3).abs() < 1e-12);
        // Continuous at the edge, monotone above it.
        let mut last = 0.0;
        for i in 0..100 {
            let s = 2.0 + f64::from(i) * 0.01;
            let k = dz.gain(s, 1.0, &[0.0; 5]).gain;
            assert!((0.0..1.0).contains(&k) && k >= last);
            last = k;
        }
    }

    #[test]
    fn sigma_modification_pulls_back_to_nominal_without_excitation() {
        // τ = 0 (no error, nothing to learn from): plain adaptation leaves a drifted γ̂ where it
        // is, σ-modification brings it back to γ0 at the rate σ.
        let sigma = DriftConfig {
            sigma_per_s: 0.1,
            ..DriftConfig::default()
        };
        let drifted = [250.0 + 40.0, 20.0, 260.0, 1.2e6, 9e4];
        let mut plain = drifted;
        let mut g = drifted;
        for _ in 0..(60.0 / TS) as usize {
            let k = sigma.gain(0.0, 0.0, &[0.0; 5]);
            g = project(
                &g,
                &adaptation_step(&g, &NOMINAL, &[0.0; 5], &RATE, &k, TS),
                &MIN,
                &MAX,
            );
            plain = project(
                &plain,
                &adaptation_step(
                    &plain,
                    &NOMINAL,
                    &[0.0; 5],
                    &RATE,
                    &AdaptationGain::PLAIN,
                    TS,
                ),
                &MIN,
                &MAX,
            );
        }
        assert_eq!(plain, drifted);
        // 60 s at σ = 0.1 s⁻¹: e^−6 ≈ 0.25 % of the offset is left, on the adapted components.
        for j in 0..3 {
            let left = (g[j] - NOMINAL[j]) / (drifted[j] - NOMINAL[j]);
            assert!(left > 0.0 && left < 0.003, "component {j}: {left}");
        }
        // Γ4 = Γ5 = 0: those never move, leak or not.
        assert_eq!(g[3..], drifted[3..]);
    }

    #[test]
    fn switching_sigma_leaves_small_deviations_alone_and_pulls_large_ones_back() {
        let cfg = DriftConfig {
            sigma_per_s: 0.1,
            sigma_switch_share: 0.1,
            ..DriftConfig::default()
        };
        // δj: each component's deviation as a share of Ωγ's width.
        let width = |j: usize| MAX[j] - MIN[j];
        let g = [
            NOMINAL[0] + 0.15 * width(0),
            NOMINAL[1] - 0.05 * width(1),
            NOMINAL[2],
            NOMINAL[3] + 0.3 * width(3),
            NOMINAL[4],
        ];
        let d = deviation(&g, &NOMINAL, &MIN, &MAX);
        for (j, want) in [0.15, 0.05, 0.0, 0.3, 0.0].into_iter().enumerate() {
            assert!((d[j] - want).abs() < 1e-12, "δ{j} {}", d[j]);
        }
        // The share: 0 up to M0, linear to 1 at 2·M0, 1 beyond; continuous.
        for (d, share) in [(0.0, 0.0), (0.1, 0.0), (0.15, 0.5), (0.2, 1.0), (0.9, 1.0)] {
            assert!((cfg.sigma_share(d) - share).abs() < 1e-12, "δ {d}");
        }
        let off = DriftConfig {
            sigma_switch_share: 0.0,
            ..cfg
        };
        assert_eq!(off.sigma_share(0.0), 1.0);
        // Per component: γ̂1 (δ 0.15) leaks at half of σ, γ̂2 (δ 0.05, inside the band) not at
        // all; γ̂4 does not adapt (Γ4 = 0) and never moves, however far off.
        let k = cfg.gain(0.0, 1.0, &d);
        assert!((k.leak_per_s[0] - 0.05).abs() < 1e-12 && k.leak_per_s[1] == 0.0);
        let step = adaptation_step(&g, &NOMINAL, &[0.0; 5], &RATE, &k, TS);
        assert!(step[0] < 0.0);
        assert_eq!(step[1..], [0.0; 4]);
        // Without a gradient, a large deviation comes back to M0 and stays there.
        let mut g = [NOMINAL[0] - 0.4 * width(0), 28.0, 360.0, 1e6, 9e4];
        for _ in 0..(120.0 / TS) as usize {
            let k = cfg.gain(0.0, 1.0, &deviation(&g, &NOMINAL, &MIN, &MAX));
            g = project(
                &g,
                &adaptation_step(&g, &NOMINAL, &[0.0; 5], &RATE, &k, TS),
                &MIN,
                &MAX,
            );
        }
        let left = deviation(&g, &NOMINAL, &MIN, &MAX)[0];
        assert!(left > 0.1 && left < 0.1005, "δ1 {left}");
    }

    #[test]
    fn e_modification_leaks_in_proportion_to_the_error_and_never_overshoots() {
        let e = DriftConfig {
            e_mod_per_deg: 0.01,
            ..DriftConfig::default()
        };
        assert_eq!(e.gain(0.0, 1.0, &[0.0; 5]).leak_per_s, [0.0; 5]);
        assert!((e.gain(30.0, 1.0, &[0.0; 5]).leak_per_s[2] - 0.3).abs() < 1e-15);
        // A huge error pulls at most all the way to γ0 in one sample, never past it.
        let g = [500.0, 35.0, 300.0, 1e6, 9e4];
        let k = e.gain(1e9, 1.0, &[0.0; 5]);
        let step = adaptation_step(&g, &NOMINAL, &[0.0; 5], &RATE, &k, TS);
        let next = project(&g, &step, &MIN, &MAX);
        assert_eq!(next[..3], NOMINAL[..3]);
    }

    #[test]
    fn the_excitation_gate_shuts_on_a_collinear_regressor_and_opens_on_a_rich_one() {
        let cfg = DriftConfig {
            excitation_window_s: 2.0,
            excitation_min: 0.05,
            ..DriftConfig::default()
        };
        // φ = (t, 2t, −t): rank one, λmin → 0, no adaptation.
        let mut m = ExcitationMonitor::new(cfg.excitation_window_s, TS);
        assert_eq!(m.value(), 0.0);
        for k in 0..2000 {
            let t = f64::from(k) * TS;
            m.step(&[1.0 + t.sin(), 2.0 * (1.0 + t.sin()), -(1.0 + t.sin())]);
        }
        assert!(m.value() < 1e-9, "{}", m.value());
        assert_eq!(cfg.gain(10.0, m.value(), &[0.0; 5]).gain, 0.0);
        // An offset and two quadrature sines: three independent directions.
        m.reset();
        for k in 0..4000 {
            let t = f64::from(k) * TS * std::f64::consts::TAU;
            m.step(&[35.0 + 20.0 * t.cos(), 60.0 * t.sin(), 40.0 - 10.0 * t.cos()]);
        }
        assert!(m.value() > 0.05, "{}", m.value());
        assert_eq!(cfg.gain(10.0, m.value(), &[0.0; 5]).gain, 1.0);
        // Off: always 1, never measured.
        let mut off = ExcitationMonitor::new(0.0, TS);
        assert_eq!(off.step(&[1.0, 1.0, 1.0]), 1.0);
        // A non-finite sample is skipped.
        let before = m.value();
        assert_eq!(m.step(&[f64::NAN, 0.0, 0.0]), before);
    }

    #[test]
    fn validation_names_the_field() {
        let bad = |c: DriftConfig| c.validate().unwrap_err().field;
        let d = DriftConfig::default();
        assert!(d.validate().is_ok());
        assert_eq!(
            bad(DriftConfig {
                dead_zone_dps: -1.0,
                ..d
            }),
            "dead_zone_dps"
        );
        assert_eq!(
            bad(DriftConfig {
                sigma_per_s: f64::NAN,
                ..d
            }),
            "sigma_per_s"
        );
        assert_eq!(
            bad(DriftConfig {
                e_mod_per_deg: -0.1,
                ..d
            }),
            "e_mod_per_deg"
        );
        assert_eq!(
            bad(DriftConfig {
                excitation_window_s: f64::INFINITY,
                ..d
            }),
            "excitation_window_s"
        );
        assert_eq!(
            bad(DriftConfig {
                excitation_window_s: 1.0,
                excitation_min: 1.5,
                ..d
            }),
            "excitation_min"
        );
        assert_eq!(
            bad(DriftConfig {
                excitation_min: 0.1,
                ..d
            }),
            "excitation_min"
        );
    }

    fn sym() -> impl Strategy<Value = [f64; 6]> {
        proptest::array::uniform6(-10.0..10.0f64)
    }

    proptest! {
        #[test]
        fn min_eigenvalue_is_below_every_rayleigh_quotient(a in sym(), v in proptest::array::uniform3(-1.0..1.0f64)) {
            let l = symmetric3_min_eigenvalue(a);
            let [a00, a01, a02, a11, a12, a22] = a;
            let av = [
                a00 * v[0] + a01 * v[1] + a02 * v[2],
                a01 * v[0] + a11 * v[1] + a12 * v[2],
                a02 * v[0] + a12 * v[1] + a22 * v[2],
            ];
            let vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            prop_assume!(vv > 1e-6);
            let rq = (v[0] * av[0] + v[1] * av[1] + v[2] * av[2]) / vv;
            prop_assert!(l <= rq + 1e-9 * (1.0 + rq.abs()), "λmin {l} > Rayleigh {rq}");
            // λmin is an eigenvalue: det(A − λI) = 0 (to rounding).
            let (b00, b11, b22) = (a00 - l, a11 - l, a22 - l);
            let det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
                + a02 * (a01 * a12 - b11 * a02);
            let scale = 1.0 + a.iter().map(|x| x.abs()).fold(0.0, f64::max).powi(3);
            prop_assert!(det.abs() <= 1e-8 * scale, "det(A − λI) = {det}");
        }

        #[test]
        fn modified_updates_stay_in_bounds(
            g0 in proptest::array::uniform5(0.0..1.0f64),
            taus in proptest::collection::vec(proptest::array::uniform5(-1e9..1e9f64), 1..40),
            s in 0.0..1e4f64,
            sigma in 0.0..50.0f64,
            e_mod in 0.0..1.0f64,
            dz in 0.0..10.0f64,
        ) {
            let cfg = DriftConfig { dead_zone_dps: dz, sigma_per_s: sigma, e_mod_per_deg: e_mod, ..DriftConfig::default() };
            let mut g = [0.0; 5];
            for j in 0..5 {
                g[j] = MIN[j] + g0[j] * (MAX[j] - MIN[j]);
            }
            let rate = [1.0, 1.0, 1.0, 1.0, 1.0];
            for tau in &taus {
                let k = cfg.gain(s, 1.0, &[0.0; 5]);
                prop_assert!((0.0..=1.0).contains(&k.gain));
                g = project(&g, &adaptation_step(&g, &NOMINAL, tau, &rate, &k, TS), &MIN, &MAX);
                for j in 0..5 {
                    prop_assert!(g[j] >= MIN[j] && g[j] <= MAX[j]);
                }
            }
        }
    }
}

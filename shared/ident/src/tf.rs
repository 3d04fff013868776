//! The identified model θ = b0/(s² + a1·s + a0)·Pv + d, its exact sampled simulation and the
//! NRMSE fit figure.
//!
//! Identification compares measured angles with this model's *simulated* output, so the
//! simulation must be exact for the class of inputs the model assumes: Pv held constant over a
//! sample (zero-order hold). It discretizes the continuous model with the matrix exponential of
//! the augmented matrix [[A, B], [0, 0]]·Ts, which is exact for such inputs (no Euler or Tustin
//! error), and starts at the equilibrium for the first input so a record needs no warm-up state.

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2};
use serde::{Deserialize, Serialize};

use crate::IdentError;

/// Continuous-time second-order model of the bending angle (deg) driven by the chamber
/// pressure (kPa gauge): θ = b0/(s² + a1·s + a0)·Pv + offset_deg.
///
/// In Eq. 4's state form (x1 = θ − offset, x2 = θ̇): γ1 = a0, γ2 = a1, γ3 = b0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TfModel {
    /// Damping coefficient, 1/s.
    pub a1: f64,
    /// Stiffness coefficient, 1/s².
    pub a0: f64,
    /// Input gain, deg/(kPa·s²).
    pub b0: f64,
    /// Constant angle offset d, deg.
    pub offset_deg: f64,
}

impl TfModel {
    pub fn new(a1: f64, a0: f64, b0: f64, offset_deg: f64) -> Self {
        Self {
            a1,
            a0,
            b0,
            offset_deg,
        }
    }

    /// Static gain b0/a0, deg/kPa.
    pub fn static_gain(&self) -> f64 {
        self.b0 / self.a0
    }

    /// Undamped natural frequency √a0/(2π), Hz (NaN unless a0 ≥ 0).
    pub fn natural_freq_hz(&self) -> f64 {
        self.a0.sqrt() / (2.0 * std::f64::consts::PI)
    }

    /// Damping ratio a1/(2√a0) (NaN unless a0 ≥ 0).
    pub fn damping(&self) -> f64 {
        self.a1 / (2.0 * self.a0.sqrt())
    }

    /// Both poles in the open left half-plane and every parameter finite.
    pub fn is_stable(&self) -> bool {
        self.as_array().iter().all(|p| p.is_finite()) && self.a1 > 0.0 && self.a0 > 0.0
    }

    /// Steady-state angle for a constant pressure, deg.
    pub fn equilibrium_deg(&self, pressure_kpa: f64) -> f64 {
        self.static_gain() * pressure_kpa + self.offset_deg
    }

    /// Simulated angle (deg) at each sample for the pressure record `u` (kPa), each value held
    /// for `ts_s`; starts at the equilibrium for `u[0]`. Output k depends on `u[..k]` only.
    pub fn simulate(&self, u: &[f64], ts_s: f64) -> Vec<f64> {
        let mut sim = TfSimulator::new(self, ts_s);
        if let Some(&u0) = u.first() {
            sim.reset_to_equilibrium(u0);
        }
        u.iter().map(|&uk| sim.step(uk)).collect()
    }

    /// NRMSE fit (%) of this model's simulation against a measured record, skipping the first
    /// `skip_s` seconds (initial-condition transient) in the comparison. Use it for validation
    /// data so the figure is computed exactly like [`crate::Identified::fit_pct`].
    pub fn fit_pct_on(
        &self,
        u: &[f64],
        y: &[f64],
        ts_s: f64,
        skip_s: f64,
    ) -> Result<f64, IdentError> {
        crate::srivc::check_record(u, y, ts_s)?;
        let skip = (skip_s.max(0.0) / ts_s).round() as usize;
        if skip + 2 > y.len() {
            return Err(IdentError::TooShort {
                samples: y.len(),
                needed: skip + 2,
            });
        }
        let yhat = self.simulate(u, ts_s);
        fit_pct(&y[skip..], &yhat[skip..])
    }

    /// [a1, a0, b0, offset_deg], the parameter order used throughout the crate.
    pub fn as_array(&self) -> [f64; 4] {
        [self.a1, self.a0, self.b0, self.offset_deg]
    }

    pub fn from_array(p: [f64; 4]) -> Self {
        Self::new(p[0], p[1], p[2], p[3])
    }

    /// Continuous state matrices (A, B) of x = [θ − d, θ̇].
    fn state_space(&self) -> (Matrix2<f64>, Vector2<f64>) {
        (
            Matrix2::new(0.0, 1.0, -self.a0, -self.a1),
            Vector2::new(0.0, self.b0),
        )
    }
}

/// Exact zero-order-hold discretization (Φ, Γ) of ẋ = A x + B u over `ts_s`.
pub(crate) fn zoh2(a: &Matrix2<f64>, b: &Vector2<f64>, ts_s: f64) -> (Matrix2<f64>, Vector2<f64>) {
    let mut m = Matrix3::zeros();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(a * ts_s));
    m.fixed_view_mut::<2, 1>(0, 2).copy_from(&(b * ts_s));
    let e = m.exp();
    (
        e.fixed_view::<2, 2>(0, 0).into_owned(),
        e.fixed_view::<2, 1>(0, 2).into_owned(),
    )
}

/// The model as a pure step function: one call per sample, no allocation.
#[derive(Debug, Clone)]
pub struct TfSimulator {
    model: TfModel,
    phi: Matrix2<f64>,
    gamma: Vector2<f64>,
    x: Vector2<f64>,
}

impl TfSimulator {
    /// Discretize `model` for sample time `ts_s`; the state starts at rest at θ = offset.
    pub fn new(model: &TfModel, ts_s: f64) -> Self {
        let (a, b) = model.state_space();
        let (phi, gamma) = zoh2(&a, &b, ts_s);
        Self {
            model: *model,
            phi,
            gamma,
            x: Vector2::zeros(),
        }
    }

    /// Put the state at the equilibrium for a constant pressure (θ = b0/a0·p + d, θ̇ = 0).
    pub fn reset_to_equilibrium(&mut self, pressure_kpa: f64) {
        self.x = Vector2::new(self.model.static_gain() * pressure_kpa, 0.0);
    }

    /// Return the angle (deg) at the current sample, then hold `pressure_kpa` for one sample
    /// time and advance. The returned angle does not depend on `pressure_kpa` (strictly proper).
    pub fn step(&mut self, pressure_kpa: f64) -> f64 {
        let angle_deg = self.x[0] + self.model.offset_deg;
        self.x = self.phi * self.x + self.gamma * pressure_kpa;
        angle_deg
    }

    /// Current angle rate, deg/s.
    pub fn rate_deg_s(&self) -> f64 {
        self.x[1]
    }
}

/// Simulated output and its exact Jacobian ∂ŷ_k/∂[a1, a0, b0, d] for the output-error
/// refinement: the sensitivity equations ṡ_p = A s_p + (∂A/∂p) x + (∂B/∂p) u are linear with
/// the same held input, so one 9×9 matrix exponential discretizes model and sensitivities
/// together exactly. The buffers are cleared and refilled.
pub(crate) fn simulate_with_jacobian(
    model: &TfModel,
    u: &[f64],
    ts_s: f64,
    yhat: &mut Vec<f64>,
    jac: &mut Vec<[f64; 4]>,
) {
    let (a1, a0, b0) = (model.a1, model.a0, model.b0);
    // State ξ = [x1, x2, s_a1 (2), s_a0 (2), s_b0 (2)], then the held input as the 9th state.
    let mut m = SMatrix::<f64, 9, 9>::zeros();
    for block in 0..4 {
        let i = 2 * block;
        m[(i, i + 1)] = 1.0;
        m[(i + 1, i)] = -a0;
        m[(i + 1, i + 1)] = -a1;
    }
    m[(1, 8)] = b0;
    m[(3, 1)] = -1.0; // ∂A/∂a1 · x = [0, −x2]
    m[(5, 0)] = -1.0; // ∂A/∂a0 · x = [0, −x1]
    m[(7, 8)] = 1.0; // ∂B/∂b0 · u = [0, u]
    let e = (m * ts_s).exp();
    let phi = e.fixed_view::<8, 8>(0, 0).into_owned();
    let gamma = e.fixed_view::<8, 1>(0, 8).into_owned();

    let u0 = u.first().copied().unwrap_or(0.0);
    // Equilibrium x1 = b0·u0/a0 and its derivatives.
    let mut xi = SMatrix::<f64, 8, 1>::zeros();
    xi[0] = b0 * u0 / a0;
    xi[4] = -b0 * u0 / (a0 * a0);
    xi[6] = u0 / a0;

    yhat.clear();
    jac.clear();
    for &uk in u {
        yhat.push(xi[0] + model.offset_deg);
        jac.push([xi[2], xi[4], xi[6], 1.0]);
        xi = phi * xi + gamma * uk;
    }
}

/// MATLAB `compare`'s NRMSE fit in percent: 100·(1 − ‖y − ŷ‖/‖y − ȳ‖).
/// 100 is a perfect fit; 0 is no better than the mean; it can be negative.
pub fn fit_pct(y: &[f64], yhat: &[f64]) -> Result<f64, IdentError> {
    if y.len() != yhat.len() {
        return Err(IdentError::LengthMismatch {
            input_len: yhat.len(),
            output_len: y.len(),
        });
    }
    if y.is_empty() {
        return Err(IdentError::TooShort {
            samples: 0,
            needed: 2,
        });
    }
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let err = y
        .iter()
        .zip(yhat)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    let spread = y
        .iter()
        .map(|a| (a - mean) * (a - mean))
        .sum::<f64>()
        .sqrt();
    if spread.is_nan() || spread <= 0.0 {
        return Err(IdentError::ConstantReference);
    }
    Ok(100.0 * (1.0 - err / spread))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed-form ZOH step of an underdamped second-order system (independent of `exp`):
    /// with σ = a1/2, ω = √(a0 − σ²), Φ = e^{−σT}[[c + σs/ω, s/ω], [−a0·s/ω, c − σs/ω]],
    /// Γ = A⁻¹(Φ − I)B.
    fn closed_form(a1: f64, a0: f64, b0: f64, t: f64) -> ([[f64; 2]; 2], [f64; 2]) {
        let sigma = a1 / 2.0;
        let w = (a0 - sigma * sigma).sqrt();
        let (s, c) = (w * t).sin_cos();
        let e = (-sigma * t).exp();
        let phi = [
            [e * (c + sigma * s / w), e * s / w],
            [-e * a0 * s / w, e * (c - sigma * s / w)],
        ];
        // A⁻¹ = [[−a1/a0, −1/a0], [1, 0]]; (Φ − I)B = b0·[φ01, φ11 − 1].
        let v = [b0 * phi[0][1], b0 * (phi[1][1] - 1.0)];
        let gamma = [(-a1 * v[0] - v[1]) / a0, v[0]];
        (phi, gamma)
    }

    #[test]
    fn zoh_matches_closed_form() {
        let m = TfModel::new(28.0, 400.0, 360.0, 0.0);
        let (a, b) = m.state_space();
        let (phi, gamma) = zoh2(&a, &b, 0.005);
        let (phi_ref, gamma_ref) = closed_form(28.0, 400.0, 360.0, 0.005);
        for i in 0..2 {
            assert!((gamma[i] - gamma_ref[i]).abs() < 1e-14 * gamma_ref[1].abs().max(1.0));
            for j in 0..2 {
                assert!((phi[(i, j)] - phi_ref[i][j]).abs() < 1e-14, "{i}{j}");
            }
        }
    }

    #[test]
    fn derived_figures() {
        let m = TfModel::new(28.0, 400.0, 360.0, 1.5);
        assert!((m.static_gain() - 0.9).abs() < 1e-15);
        assert!((m.natural_freq_hz() - 20.0 / (2.0 * std::f64::consts::PI)).abs() < 1e-12);
        assert!((m.damping() - 0.7).abs() < 1e-15);
        assert!((m.equilibrium_deg(50.0) - 46.5).abs() < 1e-12);
        assert!(m.is_stable());
        assert!(!TfModel::new(-1.0, 400.0, 360.0, 0.0).is_stable());
        assert!(!TfModel::new(28.0, f64::NAN, 360.0, 0.0).is_stable());
    }

    #[test]
    fn step_response_settles_with_known_overshoot() {
        // From equilibrium at 20 kPa, step to 60 kPa: final 0.9·60 + 1.5 = 55.5°, overshoot of
        // a ζ = 0.7 system exp(−ζπ/√(1−ζ²)) = 4.599 % of the 36° step.
        let m = TfModel::new(28.0, 400.0, 360.0, 1.5);
        let mut u = vec![20.0; 10];
        u.extend(std::iter::repeat_n(60.0, 2000));
        let y = m.simulate(&u, 0.005);
        assert!((y[0] - 19.5).abs() < 1e-12);
        assert!((y[10] - 19.5).abs() < 1e-12, "strictly proper: {}", y[10]);
        assert!((y.last().unwrap() - 55.5).abs() < 1e-9);
        let peak = y.iter().cloned().fold(f64::MIN, f64::max);
        let zeta: f64 = 0.7;
        let os = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        // Sampling at 200 Hz misses the exact peak by at most a few 1e-4 of the step.
        assert!((peak - (55.5 + 36.0 * os)).abs() < 5e-3, "{peak}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = TfModel::new(28.0, 400.0, 360.0, 1.5);
        let u: Vec<f64> = (0..600)
            .map(|k| {
                50.0 + 30.0 * (0.013 * f64::from(k)).sin() + 10.0 * (0.07 * f64::from(k)).cos()
            })
            .collect();
        let (mut y, mut jac) = (Vec::new(), Vec::new());
        simulate_with_jacobian(&m, &u, 0.005, &mut y, &mut jac);
        let y_ref = m.simulate(&u, 0.005);
        for (a, b) in y.iter().zip(&y_ref) {
            assert!((a - b).abs() < 1e-10, "{a} vs {b}");
        }
        let p = m.as_array();
        for j in 0..4 {
            let h = 1e-6 * p[j].abs().max(1.0);
            let mut hi = p;
            let mut lo = p;
            hi[j] += h;
            lo[j] -= h;
            let yh = TfModel::from_array(hi).simulate(&u, 0.005);
            let yl = TfModel::from_array(lo).simulate(&u, 0.005);
            let scale = jac.iter().map(|r| r[j].abs()).fold(0.0, f64::max);
            for k in (0..u.len()).step_by(7) {
                let fd = (yh[k] - yl[k]) / (2.0 * h);
                assert!(
                    (fd - jac[k][j]).abs() < 1e-6 * scale,
                    "param {j} sample {k}: {fd} vs {}",
                    jac[k][j]
                );
            }
        }
    }

    #[test]
    fn fit_pct_hand_computed() {
        // ȳ = 2.5, ‖y − ȳ‖ = √5, ‖y − ŷ‖ = 1 → 100·(1 − 1/√5) = 55.27864045000420.
        let fit = fit_pct(&[1.0, 2.0, 3.0, 4.0], &[1.0, 2.0, 3.0, 5.0]).unwrap();
        assert!((fit - 55.278_640_450_004_2).abs() < 1e-10, "{fit}");
        assert_eq!(fit_pct(&[1.0, 2.0], &[1.0, 2.0]).unwrap(), 100.0);
        // Predicting the mean scores 0.
        assert!(fit_pct(&[1.0, 3.0], &[2.0, 2.0]).unwrap().abs() < 1e-12);
        assert!(matches!(
            fit_pct(&[1.0, 1.0], &[1.0, 2.0]),
            Err(IdentError::ConstantReference)
        ));
        assert!(matches!(
            fit_pct(&[1.0, 2.0], &[1.0]),
            Err(IdentError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn step_simulator_equals_batch() {
        let m = TfModel::new(20.0, 300.0, 250.0, -2.0);
        let u: Vec<f64> = (0..300)
            .map(|k| if k % 50 < 25 { 30.0 } else { 70.0 })
            .collect();
        let batch = m.simulate(&u, 0.005);
        let mut sim = TfSimulator::new(&m, 0.005);
        sim.reset_to_equilibrium(u[0]);
        for (k, &uk) in u.iter().enumerate() {
            assert_eq!(sim.step(uk), batch[k]);
        }
    }
}

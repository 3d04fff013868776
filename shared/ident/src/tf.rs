//! The identified model θ = b0/(s² + a1·s + a0)·Pv + d, its exact sampled simulation and the
//! NRMSE fit figure.
//!
//! Identification compares measured angles with this model's *simulated* output, so the
//! simulation must be exact for the class of inputs identification assumes, and use the same
//! one ([`SignalHold`]): Pv held over a sample (ZOH) or, the default, Pv moving linearly from
//! one sample to the next (FOH, for the continuous chamber pressure).
//!
//! Discretization. Over one sample [t_k, t_k + Ts] write the input as
//! u(t_k + τ) = u_k + δ·τ/Ts, δ = u_{k+1} − u_k (δ = 0 for ZOH). The augmented state
//! ξ = [x, u, δ] obeys the linear, autonomous ξ̇ = M ξ with
//! M = [[A, B, 0], [0, 0, 1/Ts], [0, 0, 0]], so ξ(t_k + Ts) = exp(M·Ts)·ξ(t_k) exactly and the
//! first block row of exp(M·Ts) = [[Φ, Γ0, Γ1], ...] gives
//! x_{k+1} = Φ x_k + Γ0 u_k + Γ1 (u_{k+1} − u_k),
//! Φ = e^{A Ts}, Γ0 = ∫₀^Ts e^{A r} dr·B (the ZOH input matrix) and
//! Γ1 = (1/Ts)∫₀^Ts e^{A(Ts−s)} s ds·B (the ramp's). No Euler or Tustin error; the tests check
//! Γ1 against its closed form Γ0 − A⁻¹ΦB + A⁻²(Φ − I)B/Ts and the whole simulation against a
//! fine RK4 integration. The simulation starts at the equilibrium for the first input, so a
//! record needs no warm-up state.

use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2};
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::options::SignalHold;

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

    /// Simulated angle (deg) at each sample for the pressure record `u` (kPa) with the crate's
    /// default input hold, first-order (u linear between samples, as
    /// [`crate::SrivcOptions::default`] identifies): `simulate_with(u, ts_s, SignalHold::Foh)`.
    /// Starts at the equilibrium for `u[0]`.
    pub fn simulate(&self, u: &[f64], ts_s: f64) -> Vec<f64> {
        self.simulate_with(u, ts_s, SignalHold::Foh)
    }

    /// Simulated angle (deg) at each sample for the pressure record `u` (kPa), which moves
    /// between samples as `hold` says; starts at the equilibrium for `u[0]`. Output k depends
    /// on `u[..k]` (ZOH) or `u[..=k]` (FOH) only. Use the hold the model was identified with
    /// ([`crate::Identified::input_hold`]).
    pub fn simulate_with(&self, u: &[f64], ts_s: f64, hold: SignalHold) -> Vec<f64> {
        let mut sim = TfSimulator::with_hold(self, ts_s, hold);
        if let Some(&u0) = u.first() {
            sim.reset_to_equilibrium(u0);
        }
        u.iter().map(|&uk| sim.step(uk)).collect()
    }

    /// NRMSE fit (%) of this model's simulation (default FOH input, like [`Self::simulate`])
    /// against a measured record, skipping the first `skip_s` seconds (initial-condition
    /// transient) in the comparison.
    pub fn fit_pct_on(
        &self,
        u: &[f64],
        y: &[f64],
        ts_s: f64,
        skip_s: f64,
    ) -> Result<f64, IdentError> {
        self.fit_pct_on_with(u, y, ts_s, skip_s, SignalHold::Foh)
    }

    /// [`Self::fit_pct_on`] with an explicit input hold. With the hold the model was identified
    /// with, the figure is computed exactly like [`crate::Identified::fit_pct`].
    pub fn fit_pct_on_with(
        &self,
        u: &[f64],
        y: &[f64],
        ts_s: f64,
        skip_s: f64,
        hold: SignalHold,
    ) -> Result<f64, IdentError> {
        crate::srivc::check_record(u, y, ts_s)?;
        let skip = (skip_s.max(0.0) / ts_s).round() as usize;
        if skip + 2 > y.len() {
            return Err(IdentError::TooShort {
                samples: y.len(),
                needed: skip + 2,
            });
        }
        let yhat = self.simulate_with(u, ts_s, hold);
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

/// Exact discretization (Φ, Γ0, Γ1) of ẋ = A x + B u over `ts_s` for an input linear within
/// the sample, u(t_k + τ) = u_k + (u_{k+1} − u_k)·τ/Ts (module docs): the first block row of
/// exp([[A, B, 0], [0, 0, 1/Ts], [0, 0, 0]]·Ts). ZOH uses Φ and Γ0 only.
pub(crate) fn discretize2(
    a: &Matrix2<f64>,
    b: &Vector2<f64>,
    ts_s: f64,
) -> (Matrix2<f64>, Vector2<f64>, Vector2<f64>) {
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(a * ts_s));
    m.fixed_view_mut::<2, 1>(0, 2).copy_from(&(b * ts_s));
    m[(2, 3)] = 1.0; // (1/Ts)·Ts
    let e = m.exp();
    (
        e.fixed_view::<2, 2>(0, 0).into_owned(),
        e.fixed_view::<2, 1>(0, 2).into_owned(),
        e.fixed_view::<2, 1>(0, 3).into_owned(),
    )
}

/// The model as a pure step function: one call per sample, no allocation.
///
/// `step(u_k)` brings the state from sample k − 1 to sample k over the interval in which the
/// input goes from u_{k−1} to u_k as the hold says (ZOH: u_{k−1} held; FOH: the line from
/// u_{k−1} to u_k), then returns θ_k. The very first call (nothing before it) only records
/// u_0. Fed a record sample by sample after [`Self::reset_to_equilibrium`]`(u[0])`, it returns
/// exactly [`TfModel::simulate_with`]'s output. With ZOH θ_k does not depend on u_k (strictly
/// proper); with FOH it does, weakly (through Γ1 ≈ b0·Ts²/6 on the angle), because the
/// interpolated pressure between t_{k−1} and t_k already moves towards u_k.
#[derive(Debug, Clone)]
pub struct TfSimulator {
    model: TfModel,
    hold: SignalHold,
    phi: Matrix2<f64>,
    gamma0: Vector2<f64>,
    /// Ramp response; zero for ZOH.
    gamma1: Vector2<f64>,
    x: Vector2<f64>,
    /// Input of the previous sample, `None` before the first step.
    u_prev: Option<f64>,
}

impl TfSimulator {
    /// Discretize `model` for sample time `ts_s` with the default FOH input (the hold of
    /// [`TfModel::simulate`]); the state starts at rest at θ = offset.
    pub fn new(model: &TfModel, ts_s: f64) -> Self {
        Self::with_hold(model, ts_s, SignalHold::Foh)
    }

    /// Discretize `model` for sample time `ts_s` with the input hold `hold`; the state starts
    /// at rest at θ = offset.
    pub fn with_hold(model: &TfModel, ts_s: f64, hold: SignalHold) -> Self {
        let (a, b) = model.state_space();
        let (phi, gamma0, gamma1) = discretize2(&a, &b, ts_s);
        let gamma1 = match hold {
            SignalHold::Zoh => Vector2::zeros(),
            SignalHold::Foh => gamma1,
        };
        Self {
            model: *model,
            hold,
            phi,
            gamma0,
            gamma1,
            x: Vector2::zeros(),
            u_prev: None,
        }
    }

    /// The input hold this simulator was built with.
    pub fn hold(&self) -> SignalHold {
        self.hold
    }

    /// Put the state at the equilibrium for a constant pressure (θ = b0/a0·p + d, θ̇ = 0),
    /// reached with the pressure at `pressure_kpa` at the previous sample.
    pub fn reset_to_equilibrium(&mut self, pressure_kpa: f64) {
        self.x = Vector2::new(self.model.static_gain() * pressure_kpa, 0.0);
        self.u_prev = Some(pressure_kpa);
    }

    /// Advance to this sample, over which the pressure moves from the previous sample's to
    /// `pressure_kpa` as the hold says, and return the angle (deg) here (type docs).
    pub fn step(&mut self, pressure_kpa: f64) -> f64 {
        if let Some(prev) = self.u_prev {
            self.x = self.phi * self.x + self.gamma0 * prev + self.gamma1 * (pressure_kpa - prev);
        }
        self.u_prev = Some(pressure_kpa);
        self.x[0] + self.model.offset_deg
    }

    /// Angle rate at the last returned sample, deg/s.
    pub fn rate_deg_s(&self) -> f64 {
        self.x[1]
    }
}

/// Simulated output and its exact Jacobian ∂ŷ_k/∂[a1, a0, b0, d] for the output-error
/// refinement: the sensitivity equations ṡ_p = A s_p + (∂A/∂p) x + (∂B/∂p) u are linear and
/// driven by the same input u(t) (held or linearly interpolated as `hold` says), so one 10×10
/// matrix exponential of the augmented system (module docs) discretizes model and
/// sensitivities together exactly. The buffers are cleared and refilled.
pub(crate) fn simulate_with_jacobian(
    model: &TfModel,
    u: &[f64],
    ts_s: f64,
    hold: SignalHold,
    yhat: &mut Vec<f64>,
    jac: &mut Vec<[f64; 4]>,
) {
    let (a1, a0, b0) = (model.a1, model.a0, model.b0);
    // State ξ = [x1, x2, s_a1 (2), s_a0 (2), s_b0 (2)], then the input u (8) and its
    // per-sample increment δ (9), u̇ = δ/Ts. M is scaled by Ts below.
    let mut m = SMatrix::<f64, 10, 10>::zeros();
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
    m[(8, 9)] = 1.0 / ts_s;
    let e = (m * ts_s).exp();
    let phi = e.fixed_view::<8, 8>(0, 0).into_owned();
    let gamma0 = e.fixed_view::<8, 1>(0, 8).into_owned();
    let gamma1 = match hold {
        SignalHold::Zoh => SMatrix::<f64, 8, 1>::zeros(),
        SignalHold::Foh => e.fixed_view::<8, 1>(0, 9).into_owned(),
    };

    let u0 = u.first().copied().unwrap_or(0.0);
    // Equilibrium x1 = b0·u0/a0 and its derivatives.
    let mut xi = SMatrix::<f64, 8, 1>::zeros();
    xi[0] = b0 * u0 / a0;
    xi[4] = -b0 * u0 / (a0 * a0);
    xi[6] = u0 / a0;

    yhat.clear();
    jac.clear();
    for (k, &uk) in u.iter().enumerate() {
        yhat.push(xi[0] + model.offset_deg);
        jac.push([xi[2], xi[4], xi[6], 1.0]);
        let next = u.get(k + 1).copied().unwrap_or(uk);
        xi = phi * xi + gamma0 * uk + gamma1 * (next - uk);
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

    /// Closed-form ramp response Γ1 = Γ0 − A⁻¹ΦB + A⁻²(Φ − I)B/T (integrate r·e^{Ar} by parts
    /// in Γ1 = Γ0 − (1/T)∫₀^T r e^{Ar} dr·B), from the closed-form Φ and Γ0 = A⁻¹(Φ − I)B.
    fn closed_form_gamma1(a1: f64, a0: f64, b0: f64, t: f64) -> [f64; 2] {
        let (phi, gamma0) = closed_form(a1, a0, b0, t);
        let ainv = |v: [f64; 2]| [(-a1 * v[0] - v[1]) / a0, v[0]];
        let phib = [phi[0][1] * b0, phi[1][1] * b0];
        let w1 = ainv(phib);
        let w2 = ainv(gamma0); // A⁻²(Φ − I)B
        [gamma0[0] - w1[0] + w2[0] / t, gamma0[1] - w1[1] + w2[1] / t]
    }

    #[test]
    fn discretization_matches_closed_form() {
        let m = TfModel::new(28.0, 400.0, 360.0, 0.0);
        let (a, b) = m.state_space();
        let ts = 0.005;
        let (phi, gamma0, gamma1) = discretize2(&a, &b, ts);
        let (phi_ref, gamma_ref) = closed_form(28.0, 400.0, 360.0, ts);
        let gamma1_ref = closed_form_gamma1(28.0, 400.0, 360.0, ts);
        for i in 0..2 {
            assert!((gamma0[i] - gamma_ref[i]).abs() < 1e-14 * gamma_ref[1].abs().max(1.0));
            assert!(
                (gamma1[i] - gamma1_ref[i]).abs() < 1e-12 * gamma1_ref[i].abs(),
                "Γ1[{i}] {} vs {}",
                gamma1[i],
                gamma1_ref[i]
            );
            for j in 0..2 {
                assert!((phi[(i, j)] - phi_ref[i][j]).abs() < 1e-14, "{i}{j}");
            }
        }
        // Series Γ1 = B·T/2 + A·B·T²/6 + A²·B·T³/24 + …, with A·B = b0·[1, −a1] and
        // A²·B = b0·[−a1, a1² − a0]: Γ1 ≈ [b0T²/6·(1 − a1T/4), b0T/2·(1 − a1T/3)].
        let g0 = 360.0 * ts * ts / 6.0 * (1.0 - 28.0 * ts / 4.0);
        let g1 = 360.0 * ts / 2.0 * (1.0 - 28.0 * ts / 3.0);
        assert!((gamma1[0] / g0 - 1.0).abs() < 2e-3, "{} vs {g0}", gamma1[0]);
        assert!((gamma1[1] / g1 - 1.0).abs() < 2e-3, "{} vs {g1}", gamma1[1]);
    }

    /// Independent check of both holds: RK4 at Ts/200 of the continuous model driven by the
    /// held (ZOH) or linearly interpolated (FOH) input, from the same equilibrium.
    #[test]
    fn simulation_matches_fine_rk4_for_both_holds() {
        let (a1, a0, b0, d) = (28.0, 400.0, 360.0, 1.5);
        let m = TfModel::new(a1, a0, b0, d);
        let ts = 0.005;
        let u: Vec<f64> = (0..800)
            .map(|k| {
                let t = f64::from(k) * ts;
                55.0 + 30.0 * (7.0 * t).sin() + 12.0 * (23.0 * t).cos() + 5.0 * (61.0 * t).sin()
            })
            .collect();
        for hold in [SignalHold::Zoh, SignalHold::Foh] {
            let sub = 200;
            let h = ts / f64::from(sub);
            let f = |x: [f64; 2], p: f64| [x[1], -a0 * x[0] - a1 * x[1] + b0 * p];
            let mut x = [b0 / a0 * u[0], 0.0];
            let mut reference = Vec::with_capacity(u.len());
            for k in 0..u.len() {
                reference.push(x[0] + d);
                let (u0, u1) = (u[k], u.get(k + 1).copied().unwrap_or(u[k]));
                let p = |tau: f64| match hold {
                    SignalHold::Zoh => u0,
                    SignalHold::Foh => u0 + (u1 - u0) * tau / ts,
                };
                for i in 0..sub {
                    let t = f64::from(i) * h;
                    let k1 = f(x, p(t));
                    let k2 = f(
                        [x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]],
                        p(t + 0.5 * h),
                    );
                    let k3 = f(
                        [x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]],
                        p(t + 0.5 * h),
                    );
                    let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]], p(t + h));
                    for j in 0..2 {
                        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
                    }
                }
            }
            let sim = m.simulate_with(&u, ts, hold);
            let worst = sim
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-9, "{hold:?}: {worst}");
        }
        // The two holds really differ on this input (about a half-sample shift).
        let z = m.simulate_with(&u, ts, SignalHold::Zoh);
        let f = m.simulate_with(&u, ts, SignalHold::Foh);
        let diff = z
            .iter()
            .zip(&f)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff > 0.1, "{diff}");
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
        let y = m.simulate_with(&u, 0.005, SignalHold::Zoh);
        assert!((y[0] - 19.5).abs() < 1e-12);
        assert!((y[10] - 19.5).abs() < 1e-12, "strictly proper: {}", y[10]);
        assert!((y.last().unwrap() - 55.5).abs() < 1e-9);
        let peak = y.iter().cloned().fold(f64::MIN, f64::max);
        let zeta: f64 = 0.7;
        let os = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        // Sampling at 200 Hz misses the exact peak by at most a few 1e-4 of the step.
        assert!((peak - (55.5 + 36.0 * os)).abs() < 5e-3, "{peak}");
        // FOH (the default): the pressure ramps from 20 to 60 kPa between samples 9 and 10, so
        // y[10] has moved by 40·Γ1[0] ≈ 40·b0·Ts²/6·(1 − a1·Ts/4) = 0.0579°, and it leads the ZOH one
        // by about half a sample; it settles at the same value.
        let yf = m.simulate(&u, 0.005);
        assert_eq!(yf, m.simulate_with(&u, 0.005, SignalHold::Foh));
        assert!((yf[9] - 19.5).abs() < 1e-12);
        let (_, _, gamma1) = discretize2(&m.state_space().0, &m.state_space().1, 0.005);
        assert!(
            (yf[10] - 19.5 - 40.0 * gamma1[0]).abs() < 1e-12,
            "{}",
            yf[10]
        );
        assert!((yf[10] - 19.5 - 0.0579).abs() < 1e-4, "{}", yf[10]);
        assert!((yf.last().unwrap() - 55.5).abs() < 1e-9);
        // Half a sample: while rising (the peak is ≈ 44 samples after the step), the FOH
        // response at k lies between the ZOH one at k and k + 1.
        for k in 10..40 {
            assert!(
                y[k] < yf[k] && yf[k] < y[k + 1],
                "{k}: {} {} {}",
                y[k],
                yf[k],
                y[k + 1]
            );
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = TfModel::new(28.0, 400.0, 360.0, 1.5);
        let u: Vec<f64> = (0..600)
            .map(|k| {
                50.0 + 30.0 * (0.013 * f64::from(k)).sin() + 10.0 * (0.07 * f64::from(k)).cos()
            })
            .collect();
        for hold in [SignalHold::Zoh, SignalHold::Foh] {
            let (mut y, mut jac) = (Vec::new(), Vec::new());
            simulate_with_jacobian(&m, &u, 0.005, hold, &mut y, &mut jac);
            let y_ref = m.simulate_with(&u, 0.005, hold);
            for (a, b) in y.iter().zip(&y_ref) {
                assert!((a - b).abs() < 1e-10, "{hold:?}: {a} vs {b}");
            }
            let p = m.as_array();
            for j in 0..4 {
                let h = 1e-6 * p[j].abs().max(1.0);
                let mut hi = p;
                let mut lo = p;
                hi[j] += h;
                lo[j] -= h;
                let yh = TfModel::from_array(hi).simulate_with(&u, 0.005, hold);
                let yl = TfModel::from_array(lo).simulate_with(&u, 0.005, hold);
                let scale = jac.iter().map(|r| r[j].abs()).fold(0.0, f64::max);
                for k in (0..u.len()).step_by(7) {
                    let fd = (yh[k] - yl[k]) / (2.0 * h);
                    assert!(
                        (fd - jac[k][j]).abs() < 1e-6 * scale,
                        "{hold:?} param {j} sample {k}: {fd} vs {}",
                        jac[k][j]
                    );
                }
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
        for hold in [SignalHold::Zoh, SignalHold::Foh] {
            let batch = m.simulate_with(&u, 0.005, hold);
            let mut sim = TfSimulator::with_hold(&m, 0.005, hold);
            assert_eq!(sim.hold(), hold);
            sim.reset_to_equilibrium(u[0]);
            for (k, &uk) in u.iter().enumerate() {
                assert_eq!(sim.step(uk), batch[k], "{hold:?} {k}");
            }
        }
        // `new` is the FOH simulator of `simulate`.
        let mut sim = TfSimulator::new(&m, 0.005);
        assert_eq!(sim.hold(), SignalHold::Foh);
        sim.reset_to_equilibrium(u[0]);
        let batch = m.simulate(&u, 0.005);
        for (k, &uk) in u.iter().enumerate() {
            assert_eq!(sim.step(uk), batch[k]);
        }
        // From rest (no reset) the first step only records the input.
        let mut sim = TfSimulator::with_hold(&m, 0.005, SignalHold::Foh);
        assert_eq!(sim.step(70.0), -2.0);
        assert!(sim.step(70.0) > -2.0);
        assert!(sim.rate_deg_s() > 0.0);
    }
}

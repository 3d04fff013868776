//! Angular rate from the sampled angle.
//!
//! The controllers need θ̇ but the inclinometer gives θ quantized to 0.0055° with ≈ 0.05°
//! noise: a raw backward difference at 200 Hz has ≈ 14 deg/s of noise. SPEC §7.4 prescribes
//! the backward difference followed by a second-order low-pass at ≈ 30 Hz (20 Hz was too slow
//! for the loop).
//!
//! **Discretization: exact.** The backward difference `d_k = (θ_k − θ_k−1)·fs` is the mean
//! rate over the interval that ends at sample k, so the filter treats it as the input held
//! over that interval and integrates the continuous filter exactly across it:
//! `x_k = Φ x_k−1 + Γ d_k`, `Φ = e^{AT}`, `Γ = ∫₀ᵀ e^{Aτ} dτ B`, computed once with a
//! matrix exponential of the augmented system. Unlike the bilinear transform this keeps the
//! cutoff and damping where they are configured (30 Hz is not small against 100 Hz Nyquist),
//! has unit DC gain (a ramp converges to its slope exactly). The staircase of interval means
//! has no lag of its own, so the lag at low frequency is the filter's group delay,
//! 2ζ/ωn ≈ 7.5 ms at the defaults (measured 7.5 ms at 1 Hz by a unit test).

use frsba_config::{Invalid, Validate, positive};
use serde::{Deserialize, Serialize};

use crate::SensorError;

/// Parameters of the rate estimator (TOML table, e.g. `[rate]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateEstimatorConfig {
    /// Low-pass natural frequency, Hz (SPEC §7.4: ≈ 30).
    pub cutoff_hz: f64,
    /// Low-pass damping ratio (0.707: maximally flat).
    pub damping: f64,
}

impl Default for RateEstimatorConfig {
    fn default() -> Self {
        Self {
            cutoff_hz: 30.0,
            damping: 0.707,
        }
    }
}

impl Validate for RateEstimatorConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("cutoff_hz", self.cutoff_hz)?;
        positive("damping", self.damping)
    }
}

/// Backward difference through an exactly discretized second-order low-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleRateEstimator {
    sample_hz: f64,
    phi: [[f64; 2]; 2],
    gamma: [f64; 2],
    state: [f64; 2],
    previous_angle_deg: Option<f64>,
}

impl AngleRateEstimator {
    /// A filter with natural frequency `cutoff_hz` and damping ratio `damping`, fed at
    /// `sample_hz`.
    pub fn new(cutoff_hz: f64, damping: f64, sample_hz: f64) -> Result<Self, SensorError> {
        RateEstimatorConfig { cutoff_hz, damping }.validate()?;
        positive("sample_hz", sample_hz)?;
        let (phi, gamma) = discretize(cutoff_hz, damping, 1.0 / sample_hz);
        Ok(Self {
            sample_hz,
            phi,
            gamma,
            state: [0.0; 2],
            previous_angle_deg: None,
        })
    }

    /// From a config table.
    pub fn from_config(config: &RateEstimatorConfig, sample_hz: f64) -> Result<Self, SensorError> {
        Self::new(config.cutoff_hz, config.damping, sample_hz)
    }

    /// The discrete transition matrix and input vector (for inspection and tests).
    pub fn matrices(&self) -> ([[f64; 2]; 2], [f64; 2]) {
        (self.phi, self.gamma)
    }

    /// Forget the history: the next sample restarts the estimate at 0 deg/s.
    pub fn reset(&mut self) {
        self.state = [0.0; 2];
        self.previous_angle_deg = None;
    }

    /// Feed the angle of this sample, deg; returns the rate estimate, deg/s. The first sample
    /// after construction or `reset` returns 0 (the actuator starts at rest).
    #[inline]
    pub fn step(&mut self, angle_deg: f64) -> f64 {
        let Some(previous) = self.previous_angle_deg.replace(angle_deg) else {
            return self.state[0];
        };
        let d = (angle_deg - previous) * self.sample_hz;
        let [x0, x1] = self.state;
        self.state = [
            self.phi[0][0] * x0 + self.phi[0][1] * x1 + self.gamma[0] * d,
            self.phi[1][0] * x0 + self.phi[1][1] * x1 + self.gamma[1] * d,
        ];
        self.state[0]
    }
}

/// Exact discretization of `ẋ = A x + B u`, `A = [[0, 1], [−ω², −2ζω]]`, `B = [0, ω²]`
/// for a held input over `dt_s`, through the exponential of the augmented 3×3 matrix.
fn discretize(cutoff_hz: f64, damping: f64, dt_s: f64) -> ([[f64; 2]; 2], [f64; 2]) {
    let w = 2.0 * std::f64::consts::PI * cutoff_hz;
    let m = [
        [0.0, dt_s, 0.0],
        [-w * w * dt_s, -2.0 * damping * w * dt_s, w * w * dt_s],
        [0.0, 0.0, 0.0],
    ];
    let e = expm3(m);
    ([[e[0][0], e[0][1]], [e[1][0], e[1][1]]], [e[0][2], e[1][2]])
}

fn mul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// Matrix exponential by scaling and squaring with a Taylor series (the scaled matrix has
/// norm ≤ 1/2, so 20 terms are far below rounding).
fn expm3(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let norm = m
        .iter()
        .map(|row| row.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut squarings = 0u32;
    let mut scale = 1.0;
    while norm * scale > 0.5 && squarings < 64 {
        scale *= 0.5;
        squarings += 1;
    }
    let a = m.map(|row| row.map(|x| x * scale));
    let mut result = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut term = result;
    for n in 1..=20 {
        term = mul3(&term, &a).map(|row| row.map(|x| x / f64::from(n)));
        for i in 0..3 {
            for j in 0..3 {
                result[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..squarings {
        result = mul3(&result, &result);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn matches_closed_form_underdamped_discretization() {
        let (fc, zeta, dt) = (30.0, 0.707, 0.005);
        let est = AngleRateEstimator::new(fc, zeta, 1.0 / dt).unwrap();
        let (phi, gamma) = est.matrices();
        // e^{AT} = e^{−σT}[cos(ωd T) I + sin(ωd T)/ωd (A + σ I)], σ = ζω, ωd = ω√(1−ζ²).
        let w = 2.0 * PI * fc;
        let sigma = zeta * w;
        let wd = w * (1.0 - zeta * zeta).sqrt();
        let (c, s) = ((wd * dt).cos(), (wd * dt).sin() / wd);
        let e = (-sigma * dt).exp();
        let expected_phi = [
            [e * (c + s * sigma), e * s],
            [e * s * (-w * w), e * (c + s * (-2.0 * zeta * w + sigma))],
        ];
        // Γ = A⁻¹(Φ − I)B = (Φ − I)·A⁻¹B and A⁻¹B = [−1, 0]ᵀ.
        let expected_gamma = [1.0 - expected_phi[0][0], -expected_phi[1][0]];
        for i in 0..2 {
            for j in 0..2 {
                let tol = 1e-12 * expected_phi[i][j].abs().max(1.0);
                assert!((phi[i][j] - expected_phi[i][j]).abs() < tol, "phi {i}{j}");
            }
            assert!(
                (gamma[i] - expected_gamma[i]).abs() < 1e-10 * expected_gamma[i].abs().max(1.0)
            );
        }
    }

    #[test]
    fn ramp_converges_to_its_slope() {
        let mut est = AngleRateEstimator::new(30.0, 0.707, 200.0).unwrap();
        assert_eq!(est.step(3.0), 0.0);
        let mut last = 0.0;
        for k in 1..400 {
            last = est.step(3.0 + 10.0 * f64::from(k) / 200.0);
        }
        assert!((last - 10.0).abs() < 1e-9, "{last}");
    }

    #[test]
    fn sine_at_one_hz_has_small_lag_and_unit_gain() {
        let fs = 200.0;
        let mut est = AngleRateEstimator::new(30.0, 0.707, fs).unwrap();
        let w = 2.0 * PI;
        let amplitude = 20.0;
        // Fit the estimate over seconds 2–4 to a·cos(wt) + b·sin(wt); the truth is
        // amplitude·w·cos(wt).
        let (mut cc, mut ss, mut cs, mut yc, mut ys) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for k in 0..800 {
            let t = f64::from(k) / fs;
            let y = est.step(amplitude * (w * t).sin());
            if k >= 400 {
                let (c, s) = ((w * t).cos(), (w * t).sin());
                cc += c * c;
                ss += s * s;
                cs += c * s;
                yc += y * c;
                ys += y * s;
            }
        }
        let det = cc * ss - cs * cs;
        let a = (yc * ss - ys * cs) / det;
        let b = (ys * cc - yc * cs) / det;
        let gain = (a * a + b * b).sqrt() / (amplitude * w);
        // y ≈ G·cos(w(t − lag)) = G·cos(wt)cos(w·lag) + G·sin(wt)sin(w·lag).
        let lag_s = b.atan2(a) / w;
        assert!((gain - 1.0).abs() < 0.01, "gain {gain}");
        // Expected ≈ 2ζ/ωn = 2·0.707/(2π·30) = 7.50 ms: the mean-rate staircase adds no lag.
        assert!((lag_s - 0.0075).abs() < 0.0005, "lag {lag_s} s");
    }

    #[test]
    fn filters_noise_compared_with_raw_difference() {
        // Quantization-like deterministic dither of ±0.05° alternating: the raw difference
        // swings ±20 deg/s at 100 Hz; a 30 Hz low-pass must cut it by far more than 5×.
        let mut est = AngleRateEstimator::new(30.0, 0.707, 200.0).unwrap();
        let mut worst = 0.0f64;
        for k in 0..400 {
            let angle = if k % 2 == 0 { 0.05 } else { -0.05 };
            let r = est.step(angle);
            if k > 100 {
                worst = worst.max(r.abs());
            }
        }
        assert!(worst < 2.0, "{worst}");
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(AngleRateEstimator::new(0.0, 0.7, 200.0).is_err());
        assert!(AngleRateEstimator::new(30.0, -1.0, 200.0).is_err());
        let SensorError::Invalid(e) = AngleRateEstimator::new(30.0, 0.7, f64::NAN).unwrap_err();
        assert_eq!(e.field, "sample_hz");
        // Over-damped and critically damped filters are fine too, and settle on a ramp.
        for zeta in [1.0, 2.0] {
            let mut est = AngleRateEstimator::new(30.0, zeta, 200.0).unwrap();
            let mut last = 0.0;
            for k in 0..400 {
                last = est.step(-5.0 * f64::from(k) / 200.0);
            }
            assert!((last + 5.0).abs() < 1e-6, "zeta {zeta}: {last}");
        }
    }

    #[test]
    fn reset_restarts_from_zero() {
        let mut est = AngleRateEstimator::new(30.0, 0.707, 200.0).unwrap();
        for k in 0..50 {
            est.step(f64::from(k));
        }
        est.reset();
        assert_eq!(est.step(100.0), 0.0);
        let mut fresh = AngleRateEstimator::new(30.0, 0.707, 200.0).unwrap();
        fresh.step(100.0);
        assert_eq!(est.step(101.0), fresh.step(101.0));
    }
}

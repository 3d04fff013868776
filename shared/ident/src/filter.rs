//! Exactly discretized state-variable filters 1/D(s), D(s) = s² + α1·s + α0.
//!
//! SVF and SRIVC need the time derivatives of the measured signals, which sampled data do not
//! have. Filtering a signal w through 1/D(s) gives w_f = w/D, w_f′ = s·w/D and w_f″ = s²·w/D
//! exactly as the states z = [w_f, w_f′] of ż1 = z2, ż2 = −α0 z1 − α1 z2 + w and
//! w_f″ = −α0 z1 − α1 z2 + w. The only approximation is how w moves between samples
//! ([`SignalHold`]); the filter itself is discretized with a matrix exponential.

use nalgebra::{Matrix2, Matrix4, Vector2};

use crate::options::SignalHold;

/// A discretized filter 1/(s² + α1·s + α0).
#[derive(Debug, Clone)]
pub(crate) struct StateVariableFilter {
    alpha1: f64,
    alpha0: f64,
    phi: Matrix2<f64>,
    /// Response to the held sample w[k].
    gamma0: Vector2<f64>,
    /// Response to the ramp (w[k+1] − w[k])·τ/T within the sample (first-order hold).
    gamma1: Vector2<f64>,
}

/// A filtered signal: w/D, s·w/D and s²·w/D at each sample.
#[derive(Debug, Clone, Default)]
pub(crate) struct Filtered {
    pub f0: Vec<f64>,
    pub f1: Vec<f64>,
    pub f2: Vec<f64>,
}

impl StateVariableFilter {
    pub fn new(alpha1: f64, alpha0: f64, ts_s: f64) -> Self {
        // Augmented state [z1, z2, w, δ] in time τ = t/T: dz/dτ = T(Az + Bw), dw/dτ = δ,
        // so w(τ) = w[k] + δ·τ with δ = w[k+1] − w[k]. exp of that 4×4 matrix gives Φ, Γ0, Γ1.
        let mut m = Matrix4::zeros();
        m[(0, 1)] = ts_s;
        m[(1, 0)] = -alpha0 * ts_s;
        m[(1, 1)] = -alpha1 * ts_s;
        m[(1, 2)] = ts_s;
        m[(2, 3)] = 1.0;
        let e = m.exp();
        Self {
            alpha1,
            alpha0,
            phi: e.fixed_view::<2, 2>(0, 0).into_owned(),
            gamma0: e.fixed_view::<2, 1>(0, 2).into_owned(),
            gamma1: e.fixed_view::<2, 1>(0, 3).into_owned(),
        }
    }

    /// Filter `w` from a zero initial state.
    pub fn filter(&self, w: &[f64], hold: SignalHold) -> Filtered {
        let n = w.len();
        let mut out = Filtered {
            f0: Vec::with_capacity(n),
            f1: Vec::with_capacity(n),
            f2: Vec::with_capacity(n),
        };
        let mut z = Vector2::zeros();
        for k in 0..n {
            out.f0.push(z[0]);
            out.f1.push(z[1]);
            out.f2.push(-self.alpha0 * z[0] - self.alpha1 * z[1] + w[k]);
            let next = match hold {
                SignalHold::Zoh => w[k],
                SignalHold::Foh => w.get(k + 1).copied().unwrap_or(w[k]),
            };
            z = self.phi * z + self.gamma0 * w[k] + self.gamma1 * (next - w[k]);
        }
        out
    }

    /// The filtered constant 1 (a unit step from t = 0): only w/D is needed (the offset's
    /// regressor), and it is exact under either hold.
    pub fn filter_constant(&self, n: usize) -> Vec<f64> {
        let mut out = Vec::with_capacity(n);
        let mut z = Vector2::zeros();
        for _ in 0..n {
            out.push(z[0]);
            z = self.phi * z + self.gamma0;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ramp w = t through 1/(s + λ)² has the closed form (zero initial state)
    /// w_f(t) = t/λ² − 2/λ³ + e^{−λt}(2/λ³ + t/λ²), and FOH reproduces a ramp exactly.
    #[test]
    fn foh_is_exact_for_a_ramp() {
        let lambda: f64 = 30.0;
        let ts = 0.005;
        let f = StateVariableFilter::new(2.0 * lambda, lambda * lambda, ts);
        let w: Vec<f64> = (0..400).map(|k| f64::from(k) * ts).collect();
        let out = f.filter(&w, SignalHold::Foh);
        let l2 = lambda * lambda;
        let l3 = l2 * lambda;
        for k in [1usize, 10, 100, 399] {
            let t = k as f64 * ts;
            let e = (-lambda * t).exp();
            let f0 = t / l2 - 2.0 / l3 + e * (2.0 / l3 + t / l2);
            // Derivative of f0: 1/λ² − e(λ(2/λ³ + t/λ²) − 1/λ²) = 1/λ² − e(1/λ² + t/λ).
            let f1 = 1.0 / l2 - e * (1.0 / l2 + t / lambda);
            assert!(
                (out.f0[k] - f0).abs() < 1e-14,
                "k={k}: {} vs {f0}",
                out.f0[k]
            );
            assert!(
                (out.f1[k] - f1).abs() < 1e-13,
                "k={k}: {} vs {f1}",
                out.f1[k]
            );
        }
        // Identity: f2 + α1 f1 + α0 f0 = w at every sample.
        for k in 0..w.len() {
            let lhs = out.f2[k] + 2.0 * lambda * out.f1[k] + l2 * out.f0[k];
            assert!((lhs - w[k]).abs() < 1e-12);
        }
    }

    /// A unit step through 1/(s² + α1 s + α0) settles at 1/α0; ZOH and the constant filter agree.
    #[test]
    fn constant_settles_at_inverse_alpha0() {
        let f = StateVariableFilter::new(28.0, 400.0, 0.005);
        let ones = vec![1.0; 1000];
        let c = f.filter_constant(1000);
        let z = f.filter(&ones, SignalHold::Zoh);
        assert!((c[999] - 1.0 / 400.0).abs() < 1e-15);
        for k in 0..1000 {
            assert!((c[k] - z.f0[k]).abs() < 1e-15);
        }
    }
}

//! Continuous-time identification of θ = b0/(s² + a1·s + a0)·Pv + d from sampled data
//! (SPEC §5): a state-variable-filter least-squares start, SRIVC iterations, an output-error
//! refinement, and a noise-robust covariance.
//!
//! Why three stages. SVF least squares is linear and needs no start, but measured-angle noise
//! sits in its regressors, so it is biased (a few %). SRIVC (Young & Jakeman 1980; Garnier &
//! Young 2004) replaces the noisy regressors by instruments built from the model's noise-free
//! simulation and prefilters with 1/Â(s); it is consistent and converges in a handful of
//! iterations from the SVF start. The output-error refinement then minimizes what the model is
//! judged by, ‖y − x̂(θ)‖² of the *simulated* output (MATLAB tfest's final step), with the exact
//! simulation and its exact Jacobian, so noise-free data give the truth to machine precision
//! when the input really moves between samples as `input_hold` says.
//!
//! Why the input hold matters. The chamber pressure is continuous; only its samples are
//! recorded. Every stage feeds the pressure to a continuous-time system (the filters, the
//! instrument simulation, the output-error simulation and its sensitivities), and they all use
//! the one `input_hold`, so the whole estimate, its covariance and its fit describe the same
//! model. Holding the samples (ZOH) delays the pressure by Ts/2 and biases a0 and b0 by about
//! +7 %; linear interpolation (FOH, the default) leaves −a0·Ts²/12 ≈ −8e-4 on a1, a0 and b0
//! (a chord exceeds a smooth signal by Ts²/12·ü on average; test `continuous_input_needs_foh`).
//!
//! The offset d enters the filtered equation A(s)·θ_f = B(s)·Pv_f + a0·d·1_f: it is estimated
//! as c = a0·d on a filtered constant and converted back (SPEC §5: without an offset a
//! nonlinear actuator makes SRIVC diverge).
//!
//! Why a sandwich covariance. The white-noise form σ̂²(JᵀJ)⁻¹ assumes independent residuals;
//! closed-loop pressure data give coloured residuals and noisy regressors, and that form
//! covered the truth in only 65 % of runs in the reference study. The Newey–West (Bartlett)
//! estimate of the score covariance over ~1 s of lags does not assume whiteness. Both are
//! reported.

use nalgebra::{DMatrix, DVector, Matrix4, SMatrix, SVector, Vector4};
use serde::{Deserialize, Serialize};

use frsba_config::Validate;

use crate::IdentError;
use crate::filter::StateVariableFilter;
use crate::linalg::{inverse4, lstsq4, solve4};
use crate::options::{SignalHold, SrivcOptions};
use crate::tf::{TfModel, fit_pct, simulate_with_jacobian};

/// Fewest samples an estimation range may have after the discarded warm-up.
const MIN_USABLE_SAMPLES: usize = 40;

/// One parameter's estimate and interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub value: f64,
    /// Standard deviation (√ of the covariance diagonal).
    pub std: f64,
    /// value − k·std, k = `interval_sigmas` (3 → 99.7 %).
    pub ci_low: f64,
    /// value + k·std.
    pub ci_high: f64,
}

impl Interval {
    fn new(value: f64, variance: f64, sigmas: f64) -> Self {
        // Rounding can leave a tiny negative variance; NaN must stay visible.
        let std = if variance.is_nan() {
            f64::NAN
        } else {
            variance.max(0.0).sqrt()
        };
        Self {
            value,
            std,
            ci_low: value - sigmas * std,
            ci_high: value + sigmas * std,
        }
    }

    /// `x` lies inside [ci_low, ci_high].
    pub fn contains(&self, x: f64) -> bool {
        (self.ci_low..=self.ci_high).contains(&x)
    }
}

/// Which stage produced the final estimate (and hence the covariance's score).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// State-variable-filter least squares only (no refinement, and `max_iterations = 0` or the
    /// first SRIVC iteration failed).
    SvfLeastSquares,
    /// SRIVC without refinement.
    Srivc,
    /// Output-error (Levenberg–Marquardt) refinement.
    OutputError,
}

/// Why the SRIVC iterations ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SrivcStop {
    /// Relative change below `tolerance`.
    Converged,
    /// `max_iterations` reached (also when it is 0).
    MaxIterations,
    /// An iterate had a1 ≤ 0 or a0 ≤ 0; the last stable iterate was kept.
    UnstableIterate,
    /// An iterate's instrument system was singular; the last iterate was kept.
    Singular,
}

/// The white-noise covariance, for comparison with the robust one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WhiteNoiseIntervals {
    pub a1: Interval,
    pub a0: Interval,
    pub b0: Interval,
    pub offset: Interval,
    /// σ̂²·(JᵀJ)⁻¹ (or the IV analogue), order [a1, a0, b0, offset_deg].
    pub covariance: [[f64; 4]; 4],
    /// Residual variance σ̂² used, deg² (simulation residual for OE, equation error for IV).
    pub sigma2: f64,
}

/// Result of [`identify`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identified {
    /// The final estimate.
    pub model: TfModel,
    /// Estimates with noise-robust (Newey–West sandwich) intervals.
    pub a1: Interval,
    pub a0: Interval,
    pub b0: Interval,
    pub offset: Interval,
    /// Noise-robust covariance, order [a1, a0, b0, offset_deg].
    pub covariance: [[f64; 4]; 4],
    /// The white-noise intervals (too optimistic on closed-loop data; for comparison).
    pub white_noise: WhiteNoiseIntervals,
    /// State-variable-filter least-squares start.
    pub svf_start: TfModel,
    /// Last stable SRIVC iterate (equal to the start if no iteration was kept).
    pub srivc: TfModel,
    /// SRIVC iterations whose estimate was kept.
    pub srivc_iterations: usize,
    pub srivc_stop: SrivcStop,
    /// Accepted Levenberg–Marquardt steps of the refinement (0 if disabled).
    pub refine_iterations: usize,
    pub method: Method,
    /// The final stage converged (SRIVC tolerance met, or the refinement's step tolerance met
    /// or no further descent possible).
    pub converged: bool,
    /// RMS of y − ŷ (simulated) over the estimation range, deg.
    pub residual_rms: f64,
    /// NRMSE fit (%) of the simulated output on the estimation data, after the warm-up.
    pub fit_pct: f64,
    /// Samples in the estimation range (after the discarded warm-up).
    pub samples_used: usize,
    /// The input hold the model was identified (and simulated) with: simulate other records
    /// with it ([`Self::simulate`]) so validation fits compare like with like.
    #[serde(default)]
    pub input_hold: SignalHold,
}

impl Identified {
    /// The identified model's simulated angle (deg) for the pressure record `u` (kPa), with
    /// the input hold it was identified with: `model.simulate_with(u, ts_s, input_hold)`.
    pub fn simulate(&self, u: &[f64], ts_s: f64) -> Vec<f64> {
        self.model.simulate_with(u, ts_s, self.input_hold)
    }

    /// NRMSE fit (%) on a held-out record, computed like [`Self::fit_pct`] (same input hold),
    /// skipping the first `skip_s` seconds.
    pub fn fit_pct_on(
        &self,
        u: &[f64],
        y: &[f64],
        ts_s: f64,
        skip_s: f64,
    ) -> Result<f64, IdentError> {
        self.model
            .fit_pct_on_with(u, y, ts_s, skip_s, self.input_hold)
    }
}

/// Check lengths, sample time and finiteness of a record.
pub(crate) fn check_record(u: &[f64], y: &[f64], ts_s: f64) -> Result<(), IdentError> {
    if u.len() != y.len() {
        return Err(IdentError::LengthMismatch {
            input_len: u.len(),
            output_len: y.len(),
        });
    }
    if !(ts_s.is_finite() && ts_s > 0.0) {
        return Err(IdentError::InvalidSampleTime { ts_s });
    }
    for (signal, data) in [("u", u), ("y", y)] {
        if let Some((index, &value)) = data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(IdentError::NonFinite {
                signal,
                index,
                value,
            });
        }
    }
    Ok(())
}

/// The fewest samples [`identify`] accepts at sample time `ts_s`: the discarded warm-up
/// (`discard_s`) and then at least [`MIN_USABLE_SAMPLES`] and two Newey–West lag windows
/// (`nw_lag_s`). A configuration can check its record lengths against it before any data exist.
pub fn min_record_samples(opts: &SrivcOptions, ts_s: f64) -> usize {
    let n0 = (opts.discard_s / ts_s).round() as usize;
    let lag = (opts.nw_lag_s / ts_s).round() as usize;
    n0 + MIN_USABLE_SAMPLES.max(2 * (lag + 1))
}

/// Identify the model from the pressure record `u` (kPa) and the angle record `y` (deg),
/// sampled every `ts_s`. Pure: no I/O.
pub fn identify(
    u: &[f64],
    y: &[f64],
    ts_s: f64,
    opts: &SrivcOptions,
) -> Result<Identified, IdentError> {
    opts.validate()?;
    check_record(u, y, ts_s)?;
    let n0 = (opts.discard_s / ts_s).round() as usize;
    let lag = (opts.nw_lag_s / ts_s).round() as usize;
    let needed = min_record_samples(opts, ts_s);
    if u.len() < needed {
        return Err(IdentError::TooShort {
            samples: u.len(),
            needed,
        });
    }
    let hold = Holds {
        input: opts.input_hold,
        output: opts.output_hold,
    };

    // 1. State-variable-filter least squares, D = (s + λ)².
    let lambda = opts.svf_lambda_rad_s;
    let svf_filter = StateVariableFilter::new(2.0 * lambda, lambda * lambda, ts_s);
    let svf_eq = FilteredEquation::build(u, y, None, &svf_filter, hold, n0);
    let theta = lstsq4(&svf_eq.phi, &svf_eq.target).ok_or(IdentError::Singular {
        stage: "state-variable-filter start",
    })?;
    let svf_start = model_from_theta(&theta);
    if !svf_start.is_stable() {
        return Err(IdentError::Unstable {
            stage: "state-variable-filter start",
            a1: svf_start.a1,
            a0: svf_start.a0,
        });
    }

    // 2. SRIVC.
    let mut srivc = svf_start;
    let mut theta = theta;
    let mut srivc_iterations = 0;
    let mut srivc_stop = SrivcStop::MaxIterations;
    for _ in 0..opts.max_iterations {
        let xhat = srivc.simulate_with(u, ts_s, hold.input);
        let filt = StateVariableFilter::new(srivc.a1, srivc.a0, ts_s);
        let eq = FilteredEquation::build(u, y, Some(&xhat), &filt, hold, n0);
        let Some(next) = eq.solve_iv() else {
            srivc_stop = SrivcStop::Singular;
            break;
        };
        let candidate = model_from_theta(&next);
        if !candidate.is_stable() {
            srivc_stop = SrivcStop::UnstableIterate;
            break;
        }
        let change = (next - theta).norm() / next.norm();
        theta = next;
        srivc = candidate;
        srivc_iterations += 1;
        if change < opts.tolerance {
            srivc_stop = SrivcStop::Converged;
            break;
        }
    }

    // 3. Output-error refinement from the better (in output error) of the two estimates.
    let mut ws = OeWorkspace::new(hold.input);
    let (model, method, refine_iterations, converged) = if opts.refine_output_error {
        let cost_srivc = ws.cost(&srivc, u, y, ts_s, n0);
        let cost_svf = ws.cost(&svf_start, u, y, ts_s, n0);
        let start = if cost_svf < cost_srivc {
            svf_start
        } else {
            srivc
        };
        let (m, it, conv) = refine_output_error(&start, u, y, ts_s, n0, opts, &mut ws);
        (m, Method::OutputError, it, conv)
    } else if srivc_iterations == 0 {
        // Nothing was asked beyond the start, or the first iteration already failed.
        let asked_for_start_only = opts.max_iterations == 0;
        (svf_start, Method::SvfLeastSquares, 0, asked_for_start_only)
    } else {
        (srivc, Method::Srivc, 0, srivc_stop == SrivcStop::Converged)
    };

    // 4. Covariances with the final method's score.
    let (robust, naive, sigma2) = match method {
        Method::OutputError => oe_covariance(&model, u, y, ts_s, n0, lag, &mut ws)?,
        Method::Srivc => {
            let xhat = model.simulate_with(u, ts_s, hold.input);
            let filt = StateVariableFilter::new(model.a1, model.a0, ts_s);
            let eq = FilteredEquation::build(u, y, Some(&xhat), &filt, hold, n0);
            eq.covariance(&theta, lag, &model)?
        }
        Method::SvfLeastSquares => svf_eq.covariance(&theta, lag, &model)?,
    };

    let yhat = model.simulate_with(u, ts_s, hold.input);
    let range = n0..u.len();
    let sse: f64 = range.clone().map(|k| (y[k] - yhat[k]).powi(2)).sum();
    let samples_used = range.len();
    let residual_rms = (sse / samples_used as f64).sqrt();
    let fit = fit_pct(&y[range.clone()], &yhat[range])?;

    let k = opts.interval_sigmas;
    let p = model.as_array();
    let iv = |cov: &Matrix4<f64>, i: usize| Interval::new(p[i], cov[(i, i)], k);
    Ok(Identified {
        model,
        a1: iv(&robust, 0),
        a0: iv(&robust, 1),
        b0: iv(&robust, 2),
        offset: iv(&robust, 3),
        covariance: to_array(&robust),
        white_noise: WhiteNoiseIntervals {
            a1: iv(&naive, 0),
            a0: iv(&naive, 1),
            b0: iv(&naive, 2),
            offset: iv(&naive, 3),
            covariance: to_array(&naive),
            sigma2,
        },
        svf_start,
        srivc,
        srivc_iterations,
        srivc_stop,
        refine_iterations,
        method,
        converged,
        residual_rms,
        fit_pct: fit,
        samples_used,
        input_hold: hold.input,
    })
}

/// Identify each of `n_windows` equal, consecutive segments of the record separately (SPEC §5
/// step 4: the spread of segment estimates covers the actuator's nonlinearity). A tail shorter
/// than a window is dropped. Results are in time order; a length mismatch of `u` and `y` gives
/// a single error.
pub fn identify_windows(
    u: &[f64],
    y: &[f64],
    ts_s: f64,
    n_windows: usize,
    opts: &SrivcOptions,
) -> Vec<Result<Identified, IdentError>> {
    if n_windows == 0 {
        return Vec::new();
    }
    if u.len() != y.len() {
        return vec![Err(IdentError::LengthMismatch {
            input_len: u.len(),
            output_len: y.len(),
        })];
    }
    let len = u.len() / n_windows;
    (0..n_windows)
        .map(|w| {
            let r = w * len..(w + 1) * len;
            identify(&u[r.clone()], &y[r], ts_s, opts)
        })
        .collect()
}

/// Parameter bounds for the controller: the union of intervals and point estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ParamBounds {
    pub min: TfModel,
    pub max: TfModel,
}

impl ParamBounds {
    /// Bounds holding one point.
    pub fn point(model: &TfModel) -> Self {
        Self {
            min: *model,
            max: *model,
        }
    }

    /// Union of the 99.7 % (robust) intervals and estimates of every item; `None` if empty.
    pub fn from_identified<'a>(items: impl IntoIterator<Item = &'a Identified>) -> Option<Self> {
        let mut iter = items.into_iter();
        let first = iter.next()?;
        let mut bounds = Self::point(&first.model);
        bounds.include_identified(first);
        for item in iter {
            bounds.include_identified(item);
        }
        Some(bounds)
    }

    /// Widen to hold an estimate and its robust interval.
    pub fn include_identified(&mut self, id: &Identified) -> &mut Self {
        self.include_model(&id.model);
        let lows = [id.a1.ci_low, id.a0.ci_low, id.b0.ci_low, id.offset.ci_low];
        let highs = [
            id.a1.ci_high,
            id.a0.ci_high,
            id.b0.ci_high,
            id.offset.ci_high,
        ];
        self.include_model(&TfModel::from_array(lows));
        self.include_model(&TfModel::from_array(highs))
    }

    /// Widen to hold a point estimate (e.g. of another band or segment).
    pub fn include_model(&mut self, model: &TfModel) -> &mut Self {
        let (mut lo, mut hi, p) = (self.min.as_array(), self.max.as_array(), model.as_array());
        for i in 0..4 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
        self.min = TfModel::from_array(lo);
        self.max = TfModel::from_array(hi);
        self
    }

    /// Every parameter of `model` lies within the bounds.
    pub fn contains(&self, model: &TfModel) -> bool {
        let (lo, hi, p) = (self.min.as_array(), self.max.as_array(), model.as_array());
        (0..4).all(|i| (lo[i]..=hi[i]).contains(&p[i]))
    }
}

fn model_from_theta(theta: &Vector4<f64>) -> TfModel {
    // θ = [a1, a0, b0, c], c = a0·d.
    TfModel::new(theta[0], theta[1], theta[2], theta[3] / theta[1])
}

fn to_array(m: &Matrix4<f64>) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            out[i][j] = m[(i, j)];
        }
    }
    out
}

/// How the input and the output move between samples inside the filters.
#[derive(Debug, Clone, Copy)]
struct Holds {
    input: SignalHold,
    output: SignalHold,
}

/// The filtered linear equation y_f″ = φᵀ[a1, a0, b0, c] over the estimation range, with the
/// instruments ζ (ζ = φ for least squares).
struct FilteredEquation {
    phi: Vec<[f64; 4]>,
    zeta: Vec<[f64; 4]>,
    target: Vec<f64>,
}

impl FilteredEquation {
    fn build(
        u: &[f64],
        y: &[f64],
        xhat: Option<&[f64]>,
        filt: &StateVariableFilter,
        hold: Holds,
        n0: usize,
    ) -> Self {
        // x̂ is a simulated *output* (a continuous signal, sampled): it gets the output's hold.
        let yf = filt.filter(y, hold.output);
        let uf = filt.filter(u, hold.input);
        let one = filt.filter_constant(u.len());
        let phi: Vec<[f64; 4]> = (n0..u.len())
            .map(|k| [-yf.f1[k], -yf.f0[k], uf.f0[k], one[k]])
            .collect();
        let zeta = match xhat {
            Some(x) => {
                let xf = filt.filter(x, hold.output);
                (n0..u.len())
                    .map(|k| [-xf.f1[k], -xf.f0[k], uf.f0[k], one[k]])
                    .collect()
            }
            None => phi.clone(),
        };
        Self {
            phi,
            zeta,
            target: yf.f2[n0..].to_vec(),
        }
    }

    /// Σζφᵀ and Σζ·target.
    fn normal(&self) -> (Matrix4<f64>, Vector4<f64>) {
        let mut m = Matrix4::zeros();
        let mut r = Vector4::zeros();
        for ((z, p), t) in self.zeta.iter().zip(&self.phi).zip(&self.target) {
            for i in 0..4 {
                r[i] += z[i] * t;
                for j in 0..4 {
                    m[(i, j)] += z[i] * p[j];
                }
            }
        }
        (m, r)
    }

    fn solve_iv(&self) -> Option<Vector4<f64>> {
        let (m, r) = self.normal();
        solve4(&m, &r)
    }

    /// Sandwich (Newey–West) and white-noise covariances of the IV/LS estimate, converted from
    /// [a1, a0, b0, c] to [a1, a0, b0, d] by the delta method (d = c/a0).
    fn covariance(
        &self,
        theta: &Vector4<f64>,
        lag: usize,
        model: &TfModel,
    ) -> Result<(Matrix4<f64>, Matrix4<f64>, f64), IdentError> {
        let singular = IdentError::Singular {
            stage: "instrumental-variable covariance",
        };
        let (m, _) = self.normal();
        let minv = inverse4(&m).ok_or(singular)?;
        let n = self.target.len();
        let mut scores = Vec::with_capacity(n);
        let mut zz = Matrix4::zeros();
        let mut sse = 0.0;
        for ((z, p), t) in self.zeta.iter().zip(&self.phi).zip(&self.target) {
            let e = t - (0..4).map(|j| p[j] * theta[j]).sum::<f64>();
            sse += e * e;
            scores.push([z[0] * e, z[1] * e, z[2] * e, z[3] * e]);
            for i in 0..4 {
                for j in 0..4 {
                    zz[(i, j)] += z[i] * z[j];
                }
            }
        }
        let sigma2 = sse / (n.saturating_sub(4).max(1)) as f64;
        let s = newey_west(&scores, lag);
        let robust = minv * s * minv.transpose();
        let naive = minv * zz * minv.transpose() * sigma2;
        // ∂[a1, a0, b0, d]/∂[a1, a0, b0, c]: d = c/a0.
        let mut t = Matrix4::identity();
        t[(3, 1)] = -model.offset_deg / model.a0;
        t[(3, 3)] = 1.0 / model.a0;
        Ok((
            t * robust * t.transpose(),
            t * naive * t.transpose(),
            sigma2,
        ))
    }
}

/// Newey–West estimate Σ_k g_k g_kᵀ + Σ_{l=1..L} (1 − l/(L+1)) Σ_k (g_k g_{k−l}ᵀ + g_{k−l} g_kᵀ).
fn newey_west(scores: &[[f64; 4]], lag: usize) -> Matrix4<f64> {
    let mut s = [[0.0f64; 4]; 4];
    for l in 0..=lag.min(scores.len().saturating_sub(1)) {
        let mut gamma = [[0.0f64; 4]; 4];
        for (a, b) in scores[l..].iter().zip(scores) {
            for i in 0..4 {
                for j in 0..4 {
                    gamma[i][j] += a[i] * b[j];
                }
            }
        }
        let w = if l == 0 {
            0.5 // Γ0 + Γ0ᵀ below counts it twice
        } else {
            1.0 - l as f64 / (lag as f64 + 1.0)
        };
        for i in 0..4 {
            for j in 0..4 {
                s[i][j] += w * (gamma[i][j] + gamma[j][i]);
            }
        }
    }
    Matrix4::from_fn(|i, j| s[i][j])
}

/// Buffers reused across the refinement's simulations, and the input hold they all use.
#[derive(Debug)]
struct OeWorkspace {
    input_hold: SignalHold,
    yhat: Vec<f64>,
    jac: Vec<[f64; 4]>,
}

impl OeWorkspace {
    fn new(input_hold: SignalHold) -> Self {
        Self {
            input_hold,
            yhat: Vec::new(),
            jac: Vec::new(),
        }
    }

    /// Σ (y − ŷ)² over k ≥ n0.
    fn cost(&mut self, model: &TfModel, u: &[f64], y: &[f64], ts_s: f64, n0: usize) -> f64 {
        if !model.is_stable() {
            return f64::INFINITY;
        }
        let sim = model.simulate_with(u, ts_s, self.input_hold);
        let c: f64 = (n0..u.len()).map(|k| (y[k] - sim[k]).powi(2)).sum();
        if c.is_finite() { c } else { f64::INFINITY }
    }

    fn linearize(&mut self, model: &TfModel, u: &[f64], ts_s: f64) {
        simulate_with_jacobian(
            model,
            u,
            ts_s,
            self.input_hold,
            &mut self.yhat,
            &mut self.jac,
        );
    }
}

/// Levenberg–Marquardt on ‖y − ŷ(p)‖², p = [a1, a0, b0, d], with Marquardt's column scaling.
/// Steps that make the model unstable are rejected like steps that raise the cost.
/// Returns (estimate, accepted steps, converged).
fn refine_output_error(
    start: &TfModel,
    u: &[f64],
    y: &[f64],
    ts_s: f64,
    n0: usize,
    opts: &SrivcOptions,
    ws: &mut OeWorkspace,
) -> (TfModel, usize, bool) {
    let mut p = *start;
    let mut cost = ws.cost(&p, u, y, ts_s, n0);
    let mut mu: f64 = 1e-8;
    let mut accepted = 0;
    let n = u.len() - n0;
    for _ in 0..opts.refine_max_iterations {
        ws.linearize(&p, u, ts_s);
        let mut scale = [0.0f64; 4];
        for row in &ws.jac[n0..] {
            for j in 0..4 {
                scale[j] += row[j] * row[j];
            }
        }
        for s in &mut scale {
            *s = s.sqrt().max(f64::MIN_POSITIVE);
        }
        // Augmented least squares [J·D⁻¹; √μ·I] δs = [r; 0], δ = D⁻¹ δs. With J·D⁻¹ = Q·R
        // (thin QR, once per linearization) it reduces to [R; √μ·I] δs = [Qᵀr; 0], 8×4.
        let js = DMatrix::from_fn(n, 4, |i, j| ws.jac[n0 + i][j] / scale[j]);
        let r = DVector::from_fn(n, |i, _| y[n0 + i] - ws.yhat[n0 + i]);
        let qr = js.qr();
        let qtr = qr.q().tr_mul(&r);
        let rmat = qr.r();
        let mut improved = false;
        let mut last_rel_step = f64::INFINITY;
        while mu < 1e12 {
            let a = SMatrix::<f64, 8, 4>::from_fn(|i, j| {
                if i < 4 {
                    rmat[(i, j)]
                } else if i - 4 == j {
                    mu.sqrt()
                } else {
                    0.0
                }
            });
            let b = SVector::<f64, 8>::from_fn(|i, _| if i < 4 { qtr[i] } else { 0.0 });
            let Ok(ds) = a.svd(true, true).solve(&b, 0.0) else {
                break;
            };
            let p_arr = p.as_array();
            let mut q = p_arr;
            let mut rel = 0.0f64;
            for j in 0..4 {
                let d = ds[j] / scale[j];
                q[j] += d;
                rel = rel.max(d.abs() / p_arr[j].abs().max(1e-12));
            }
            last_rel_step = rel;
            let candidate = TfModel::from_array(q);
            let c = ws.cost(&candidate, u, y, ts_s, n0);
            if c <= cost {
                p = candidate;
                cost = c;
                mu = (mu / 3.0).max(1e-12);
                improved = true;
                break;
            }
            mu *= 4.0;
        }
        if !improved {
            // No step lowers the cost: a minimum to working precision.
            return (p, accepted, true);
        }
        accepted += 1;
        if last_rel_step < opts.refine_tolerance {
            return (p, accepted, true);
        }
    }
    (p, accepted, false)
}

/// Output-error covariances at the estimate: robust (JᵀJ)⁻¹·S_NW·(JᵀJ)⁻¹ with scores
/// g_k = J_kᵀ e_k, and white-noise σ̂²(JᵀJ)⁻¹.
fn oe_covariance(
    model: &TfModel,
    u: &[f64],
    y: &[f64],
    ts_s: f64,
    n0: usize,
    lag: usize,
    ws: &mut OeWorkspace,
) -> Result<(Matrix4<f64>, Matrix4<f64>, f64), IdentError> {
    ws.linearize(model, u, ts_s);
    let mut jtj = Matrix4::zeros();
    let mut scores = Vec::with_capacity(u.len() - n0);
    let mut sse = 0.0;
    for k in n0..u.len() {
        let row = &ws.jac[k];
        let e = y[k] - ws.yhat[k];
        sse += e * e;
        scores.push([row[0] * e, row[1] * e, row[2] * e, row[3] * e]);
        for i in 0..4 {
            for j in 0..4 {
                jtj[(i, j)] += row[i] * row[j];
            }
        }
    }
    let inv = inverse4(&jtj).ok_or(IdentError::Singular {
        stage: "output-error covariance",
    })?;
    let n = scores.len();
    let sigma2 = sse / (n.saturating_sub(4).max(1)) as f64;
    let s = newey_west(&scores, lag);
    Ok((inv * s * inv, inv * sigma2, sigma2))
}

//! The adaptive robust controller (ARC, SPEC §7) and its Γ = 0 variant, the smoothed sliding-mode
//! controller (SMC, §7.6 C2).
//!
//! Two-step backstepping. Step 1 turns the angle error into a desired chamber pressure Pvd
//! ([`desired_pressure`], Eqs. 15–22 with the robust term of §7.4); step 2 turns the pressure
//! discrepancy S2 = Pv − Pvd into a duty for the active valve ([`duty_law`], Eqs. 23–30 with the
//! w2 weighting of §7.3). Both are pure functions of their arguments, so the unit tests can check
//! every partial derivative of Pvd against finite differences — Ṗvdc is built from them and an
//! error there would silently turn into a wrong feed-forward.
//!
//! **Why w2.** In degree/kPa units the paper's V2 = V1 + S2²/2 weighs one kPa of pressure error
//! like one deg/s of S1; the −γ̂3·S1 term then dominates the duty and the loop limit-cycles
//! against the PWM latching. V2 = V1 + (w2/2)·S2² with w2 ≈ 200 rebalances it: the duty law uses
//! −γ̂3·S1/w2, φc3 = S1/w2 − ∂Pvd/∂x2·Pv and τ = [τ1, 0, 0] + w2·φc·S2.
//!
//! **Offset.** The identified model is θ = b0/(s² + a1 s + a0)·Pv + d. The model terms use
//! x1 − d (written `x1m` below); the tracking error e = x1 − θd stays on the measured angle.
//!
//! **Per-sample order** (no algebraic loop), exactly SPEC §7:
//! w, Pvda, S1, h1², Pvd and its partials → S2 → τ1..3 and dγ̂1..3 → Ṗvdc → mode (§7.5) and f →
//! uida, φc4,5, h2, u = clamp(uida + uids1 + uids2, 0, 1), minimum-pulse rule, to the active
//! valve, 0 to the other; Hold → both 0 → τ4,5 → projected update of γ̂, frozen in Hold.
//!
//! The update is the projected gradient with the drift remedies of `[arc.drift]`
//! ([`crate::adaptation`]): Δγ̂ = Ts·Γ·κ·τ − min(1, Ts·leak)·(γ̂ − γ0), κ from the dead zone on
//! |S| = √(S1² + w2·S2²) and the excitation gate, leak = σ + σe·|S|; all off gives Ts·Γ·τ.
//!
//! Choices documented here:
//! - dγ̂1..3 in Ṗvdc is the rate of the discrete projected update, (project(γ̂, Δγ̂) − γ̂)/Ts,
//!   i.e. the rate γ̂ will really move with if the sample is not a Hold. The mode is chosen from
//!   Ṗvdc, so that rate cannot know yet whether the sample will freeze adaptation.
//! - The output reports the γ̂ this sample's law used (before the update).
//! - A non-finite input, or a non-finite duty (which valid inputs cannot produce), gives the
//!   safe output: Hold, both valves closed, γ̂ untouched.

use frsba_config::{Invalid, Validate, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::adaptation::{
    AdaptationGain, DriftConfig, ExcitationMonitor, adaptation_step, deviation,
};
use crate::mode::{ModeConfig, ModeInput, ModeSelector};
use crate::model::ControllerModel;
use crate::projection::project;
use crate::valve::{clamp_flow, full_open_rate_kpa_s, min_pulse};
use crate::{ControlError, ControlInput, ControlOutput, Controller, Reference, check_sample_time};

/// Gains of ARC and SMC (the `[arc]` and `[smc]` tables).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArcConfig {
    /// KS1 of S1 = ė + KS1·e, s⁻¹.
    pub k_s1: f64,
    /// K1 of Pvds1 = −K1·S1/γ3min, s⁻¹.
    pub k1: f64,
    /// K2 of uids1 = −K2·S2/(γ4min·f), s⁻¹.
    pub k2: f64,
    /// ε1 of the step-1 robust term (larger = gentler).
    pub eps1: f64,
    /// ε2 of the step-2 robust term.
    pub eps2: f64,
    /// δ1 added to h1².
    pub delta1: f64,
    /// δ2 added to h2.
    pub delta2: f64,
    /// Weight of the pressure error in V2 = V1 + (w2/2)·S2² (SPEC §7.3).
    pub w2: f64,
    /// Diagonal of Γ (adaptation rates of γ̂1..γ̂5); all 0 for SMC.
    pub adaptation_rate: [f64; 5],
    /// Lower bound on |f| wherever the law divides by it, kPa/s (f: the active valve's
    /// full-open pressure rate, [`crate::valve::full_open_rate_kpa_s`]).
    pub f_min_kpa_s: f64,
    /// Apply the minimum-pulse rule (a duty in [udz, u_min) becomes u_min, below udz 0).
    pub min_pulse: bool,
    /// Include ∂Pvd/∂γ̂·γ̂̇ in the computable Ṗvdc (SPEC §7.3: the exact derivative the
    /// backstepping needs). `false` drops it: γ̂̇ is Γ·τ, and τ carries the sensors' noise
    /// through S1 and S2, so the term feeds that noise, times 1/Ts, into ρ and the duty
    /// (docs/tuning.md §4 measures both). Irrelevant for SMC (γ̂̇ = 0).
    #[serde(default = "yes")]
    pub adaptation_in_pvdc_rate: bool,
    /// Where Ṗvdc's ẋ2 comes from: at 0 the model's x̂̇2 = −γ̂1·x1m − γ̂2·x2 + γ̂3·Pv (SPEC
    /// §7.3); above 0 the measured rate differentiated through a first-order low-pass with
    /// this corner, Hz (below the Nyquist frequency). A difference of large model terms, x̂̇2
    /// takes the sign of the model's error on an actuator the linear model fits poorly, and the
    /// mode rule follows it (docs/tuning.md §6).
    #[serde(default)]
    pub acceleration_lowpass_hz: f64,
    /// Working-mode selection.
    pub mode: ModeConfig,
    /// What keeps γ̂ from drifting besides the projection (`[arc.drift]`, all off by default:
    /// the plain projected gradient of SPEC §7.4). Irrelevant for SMC (Γ = 0).
    #[serde(default)]
    pub drift: DriftConfig,
}

impl Default for ArcConfig {
    /// SPEC §7.6: K1 = K2 = KS1 = 10, ε1 = 1e7, ε2 = 1e5, δ1 = δ2 = 1, w2 = 200,
    /// Γ = diag(0.005, 0, 0, 0, 0), f_min = 0.14 kPa/s, minimum pulse on, rate mode rule.
    fn default() -> Self {
        Self {
            k_s1: 10.0,
            k1: 10.0,
            k2: 10.0,
            eps1: 1e7,
            eps2: 1e5,
            delta1: 1.0,
            delta2: 1.0,
            w2: 200.0,
            adaptation_rate: [0.005, 0.0, 0.0, 0.0, 0.0],
            // SPEC's 1e-7 kg/s of mass flow, at the default plant's R·T/(Sp·V) = 1.40e6 kPa/kg.
            f_min_kpa_s: 0.14,
            min_pulse: true,
            adaptation_in_pvdc_rate: true,
            acceleration_lowpass_hz: 0.0,
            mode: ModeConfig::default(),
            drift: DriftConfig::default(),
        }
    }
}

fn yes() -> bool {
    true
}

impl ArcConfig {
    /// The SMC defaults: the ARC defaults with Γ = 0.
    pub fn smc_default() -> Self {
        Self {
            adaptation_rate: [0.0; 5],
            ..Self::default()
        }
    }

    /// True when every adaptation rate is zero (the law is then SMC).
    pub fn is_smc(&self) -> bool {
        self.adaptation_rate.iter().all(|&g| g == 0.0)
    }

    fn step_two(&self) -> StepTwoGains {
        StepTwoGains {
            k2: self.k2,
            eps2: self.eps2,
            delta2: self.delta2,
        }
    }
}

impl Validate for ArcConfig {
    fn validate(&self) -> Result<(), Invalid> {
        positive("k_s1", self.k_s1)?;
        positive("k1", self.k1)?;
        positive("k2", self.k2)?;
        positive("eps1", self.eps1)?;
        positive("eps2", self.eps2)?;
        non_negative("delta1", self.delta1)?;
        non_negative("delta2", self.delta2)?;
        positive("w2", self.w2)?;
        for (j, &g) in self.adaptation_rate.iter().enumerate() {
            non_negative(&format!("adaptation_rate[{j}]"), g)?;
        }
        positive("f_min_kpa_s", self.f_min_kpa_s)?;
        non_negative("acceleration_lowpass_hz", self.acceleration_lowpass_hz)?;
        self.drift.validate().map_err(|e| e.within("drift"))?;
        self.mode.validate().map_err(|e| e.within("mode"))
    }
}

/// Step 1's result: the desired pressure and everything Ṗvdc and the adaptation need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesiredPressure {
    /// Pvd = Pvda + Pvds1 + Pvds2, kPa.
    pub pvd: f64,
    /// Model-compensation part Pvda = (γ̂1(x1 − d) + γ̂2·x2 − w)/γ̂3, kPa.
    pub pvda: f64,
    /// S1 = ė + KS1·e, deg/s.
    pub s1: f64,
    /// h1² = 3[(γM1 x1)² + (γM2 x2)² + (γM3 Pvda)²] + δ1.
    pub h1_sq: f64,
    /// ∂Pvd/∂x1, kPa/deg.
    pub dpvd_dx1: f64,
    /// ∂Pvd/∂x2, kPa/(deg/s).
    pub dpvd_dx2: f64,
    /// ∂Pvd/∂t through the reference, kPa/s.
    pub dpvd_dt: f64,
    /// ∂Pvd/∂γ̂j, j = 1..3.
    pub dpvd_dgamma: [f64; 3],
}

/// Step 1 (SPEC §7.2, §7.4): the desired pressure at the measured angle `x1_deg`, rate
/// `x2_dps` and reference, with the estimate `gamma_hat`, and its partial derivatives.
pub fn desired_pressure(
    x1_deg: f64,
    x2_dps: f64,
    reference: &Reference,
    gamma_hat: &[f64; 5],
    cfg: &ArcConfig,
    model: &ControllerModel,
) -> DesiredPressure {
    let [g1, g2, g3, _, _] = *gamma_hat;
    let gm = model.gamma_range();
    let g3_min = model.gamma_min[2];
    let ks1 = cfg.k_s1;
    let x1m = x1_deg - model.offset_deg;
    let x2 = x2_dps;

    let e = x1_deg - reference.angle_deg;
    let e_dot = x2 - reference.rate_dps;
    let s1 = e_dot + ks1 * e;
    let w = ks1 * e_dot - reference.accel_dps2;
    let pvda = (g1 * x1m + g2 * x2 - w) / g3;

    let c = [
        3.0 * gm[0] * gm[0],
        3.0 * gm[1] * gm[1],
        3.0 * gm[2] * gm[2],
    ];
    let h1_sq = c[0] * x1m * x1m + c[1] * x2 * x2 + c[2] * pvda * pvda + cfg.delta1;
    let four_eps1 = 4.0 * cfg.eps1;
    let ks = cfg.k1 + h1_sq / four_eps1;
    let pvd = pvda - ks * s1 / g3_min;

    // Partials of Pvda.
    let dpvda_dx1 = g1 / g3;
    let dpvda_dx2 = (g2 - ks1) / g3;
    let dpvda_dt = (ks1 * reference.accel_dps2 + reference.jerk_dps3) / g3;
    let dpvda_dg = [x1m / g3, x2 / g3, -pvda / g3];
    // Partials of S1.
    let ds1_dx1 = ks1;
    let ds1_dx2 = 1.0;
    let ds1_dt = -(reference.accel_dps2 + ks1 * reference.rate_dps);
    // Partials of h1².
    let dh_dx1 = 2.0 * c[0] * x1m + 2.0 * c[2] * pvda * dpvda_dx1;
    let dh_dx2 = 2.0 * c[1] * x2 + 2.0 * c[2] * pvda * dpvda_dx2;
    let dh_dt = 2.0 * c[2] * pvda * dpvda_dt;

    let partial = |dpvda: f64, dh: f64, ds1: f64| dpvda - (dh * s1 / four_eps1 + ks * ds1) / g3_min;
    let mut dpvd_dgamma = [0.0; 3];
    for j in 0..3 {
        let dh = 2.0 * c[2] * pvda * dpvda_dg[j];
        dpvd_dgamma[j] = dpvda_dg[j] - dh * s1 / (four_eps1 * g3_min);
    }
    DesiredPressure {
        pvd,
        pvda,
        s1,
        h1_sq,
        dpvd_dx1: partial(dpvda_dx1, dh_dx1, ds1_dx1),
        dpvd_dx2: partial(dpvda_dx2, dh_dx2, ds1_dx2),
        dpvd_dt: partial(dpvda_dt, dh_dt, ds1_dt),
        dpvd_dgamma,
    }
}

/// The gains of step 2 alone (shared by ARC and the inner pressure loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTwoGains {
    pub k2: f64,
    pub eps2: f64,
    pub delta2: f64,
}

/// Step 2's result for the active valve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DutyLaw {
    /// uid = uida + uids1 + uids2 (before clamping and the minimum-pulse rule).
    pub uid: f64,
    /// Model compensation uida = (γ̂5 f + q)/(γ̂4 f).
    pub uida: f64,
    /// Linear feedback uids1 = −K2·S2/(γ4min f).
    pub uids1: f64,
    /// Robust feedback uids2 = −h2²·S2/(4 ε2 γ4min f).
    pub uids2: f64,
    /// h2 = Σ γMj·|φc,j| + δ2.
    pub h2: f64,
    /// The regressor φc = [φc1, φc2, φc3, f·uida, −f].
    pub phi_c: [f64; 5],
}

/// Step 2 (SPEC §7.3–7.4) for the active valve with signed flow term `f_kpa_s` (its full-open
/// pressure rate, already clamped away
/// from 0). `rate_demand_kpa_s` is q = Ṗvdc − γ̂3·S1/w2 for ARC, Ṗvd for the pressure loop;
/// `phi_c123` the first three entries of φc (0 for the pressure loop).
pub fn duty_law(
    f_kpa_s: f64,
    rate_demand_kpa_s: f64,
    s2_kpa: f64,
    phi_c123: [f64; 3],
    gamma_hat: &[f64; 5],
    gains: &StepTwoGains,
    model: &ControllerModel,
) -> DutyLaw {
    let f = f_kpa_s;
    let g4_min = model.gamma_min[3];
    let gm = model.gamma_range();
    let uida = (gamma_hat[4] * f + rate_demand_kpa_s) / (gamma_hat[3] * f);
    let uids1 = -gains.k2 * s2_kpa / (g4_min * f);
    let phi_c = [phi_c123[0], phi_c123[1], phi_c123[2], f * uida, -f];
    let mut h2 = gains.delta2;
    for j in 0..5 {
        h2 += gm[j] * phi_c[j].abs();
    }
    let uids2 = -h2 * h2 * s2_kpa / (4.0 * gains.eps2 * g4_min * f);
    DutyLaw {
        uid: uida + uids1 + uids2,
        uida,
        uids1,
        uids2,
        h2,
        phi_c,
    }
}

/// Intermediate values of one ARC sample, for tests and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcTrace {
    pub desired: DesiredPressure,
    /// Ṗvdc, kPa/s.
    pub pvdc_rate_kpa_s: f64,
    /// ρ = Ṗvdc − γ̂3·S1/w2 − K2·S2, kPa/s (the rate mode rule's input).
    pub rho_kpa_s: f64,
    /// Signed, clamped flow term f of the active valve (0 in Hold), kPa/s.
    pub flow_kpa_s: f64,
    /// Step 2's terms (None in Hold).
    pub law: Option<DutyLaw>,
    /// τ used for the update (zeros in Hold).
    pub tau: [f64; 5],
    /// The share of the gradient step and the leak of this sample (`[arc.drift]`).
    pub adaptation: AdaptationGain,
}

/// ARC (Γ > 0) or SMC (Γ = 0): the two-step backstepping law with projection-based adaptation.
#[derive(Debug, Clone)]
pub struct Arc {
    cfg: ArcConfig,
    model: ControllerModel,
    sample_time_s: f64,
    gamma_hat: [f64; 5],
    selector: ModeSelector,
    excitation: ExcitationMonitor,
    acceleration: RateDerivative,
    name: &'static str,
}

/// The measured rate's derivative through a first-order low-pass (`acceleration_lowpass_hz`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RateDerivative {
    /// Low-pass coefficient per sample, 1 − exp(−2π·fc·Ts).
    alpha: f64,
    previous_rate_dps: Option<f64>,
    value_dps2: f64,
}

impl RateDerivative {
    fn new(corner_hz: f64, sample_time_s: f64) -> Self {
        Self {
            alpha: 1.0 - (-2.0 * std::f64::consts::PI * corner_hz * sample_time_s).exp(),
            previous_rate_dps: None,
            value_dps2: 0.0,
        }
    }

    /// One sample of a finite rate; the first sample gives 0 (no difference yet).
    fn step(&mut self, rate_dps: f64, sample_time_s: f64) -> f64 {
        let raw = self
            .previous_rate_dps
            .map_or(0.0, |p| (rate_dps - p) / sample_time_s);
        self.previous_rate_dps = Some(rate_dps);
        self.value_dps2 += self.alpha * (raw - self.value_dps2);
        self.value_dps2
    }

    fn reset(&mut self) {
        self.previous_rate_dps = None;
        self.value_dps2 = 0.0;
    }
}

impl Arc {
    /// ARC with the given gains; γ̂ starts at the model's nominal γ. The name is "SMC" if Γ = 0.
    pub fn new(
        cfg: ArcConfig,
        model: ControllerModel,
        sample_time_s: f64,
    ) -> Result<Self, ControlError> {
        cfg.validate().map_err(ControlError::Config)?;
        model.validate().map_err(ControlError::Model)?;
        check_sample_time(sample_time_s)?;
        let nyquist_hz = 0.5 / sample_time_s;
        if cfg.acceleration_lowpass_hz >= nyquist_hz {
            return Err(ControlError::Config(Invalid::new(
                "acceleration_lowpass_hz",
                cfg.acceleration_lowpass_hz,
                format!("must be below the Nyquist frequency, {nyquist_hz} Hz (0 = the model's)"),
            )));
        }
        let name = if cfg.is_smc() { "SMC" } else { "ARC" };
        Ok(Self {
            selector: ModeSelector::new(cfg.mode),
            excitation: ExcitationMonitor::new(cfg.drift.excitation_window_s, sample_time_s),
            acceleration: RateDerivative::new(cfg.acceleration_lowpass_hz, sample_time_s),
            gamma_hat: model.gamma_nominal,
            cfg,
            model,
            sample_time_s,
            name,
        })
    }

    /// SMC: the same law with Γ forced to 0 (SPEC §7.6 C2).
    pub fn smc(
        cfg: ArcConfig,
        model: ControllerModel,
        sample_time_s: f64,
    ) -> Result<Self, ControlError> {
        Self::new(
            ArcConfig {
                adaptation_rate: [0.0; 5],
                ..cfg
            },
            model,
            sample_time_s,
        )
    }

    pub fn config(&self) -> &ArcConfig {
        &self.cfg
    }

    pub fn model(&self) -> &ControllerModel {
        &self.model
    }

    /// The current estimate γ̂ (what the next sample will use).
    pub fn gamma_hat(&self) -> [f64; 5] {
        self.gamma_hat
    }

    /// Back to γ̂ = nominal, mode Hold.
    pub fn reset(&mut self) {
        self.gamma_hat = self.model.gamma_nominal;
        self.selector.reset();
        self.excitation.reset();
        self.acceleration.reset();
    }

    fn safe_output(&mut self) -> ControlOutput {
        // Drive the selector to Hold too, so the dwell restarts from a defined state.
        self.selector.step(&ModeInput {
            rho_kpa_s: f64::NAN,
            ..ModeInput::default()
        });
        ControlOutput {
            gamma_hat: self.gamma_hat,
            ..ControlOutput::HOLD
        }
    }

    /// One sample, with its intermediate values.
    pub fn step_traced(&mut self, input: &ControlInput) -> (ControlOutput, ArcTrace) {
        let r = &input.reference;
        let finite = [
            input.angle_deg,
            input.rate_dps,
            input.pressure_kpa,
            input.supply_kpa,
            r.angle_deg,
            r.rate_dps,
            r.accel_dps2,
            r.jerk_dps3,
        ]
        .iter()
        .all(|v| v.is_finite());
        let g = self.gamma_hat;
        let x1 = input.angle_deg;
        let x2 = input.rate_dps;
        let pv = input.pressure_kpa;
        let x1m = x1 - self.model.offset_deg;
        let cfg = &self.cfg;
        let ts = self.sample_time_s;
        let (gmin, gmax) = (&self.model.gamma_min, &self.model.gamma_max);

        // Step 1: w, Pvda, S1, h1², Pvd and its partials.
        let dp = desired_pressure(x1, x2, r, &g, cfg, &self.model);
        // S2.
        let s2 = pv - dp.pvd;
        // τ1..3 and dγ̂1..3 (w2-weighted, SPEC §7.3).
        let phi_b = [-x1m, -x2, dp.pvda];
        let phi_c123 = [
            dp.dpvd_dx2 * x1m,
            dp.dpvd_dx2 * x2,
            dp.s1 / cfg.w2 - dp.dpvd_dx2 * pv,
        ];
        let mut tau = [0.0; 5];
        for j in 0..3 {
            tau[j] = phi_b[j] * dp.s1 + cfg.w2 * phi_c123[j] * s2;
        }
        // The drift remedies of [arc.drift]: dead zone on |S|, leak toward γ0, excitation gate.
        let excitation = if finite {
            self.excitation.step(&phi_b)
        } else {
            self.excitation.value()
        };
        let s_norm = (dp.s1 * dp.s1 + cfg.w2 * s2 * s2).sqrt();
        let gamma0 = &self.model.gamma_nominal;
        let adaptation = cfg
            .drift
            .gain(s_norm, excitation, &deviation(&g, gamma0, gmin, gmax));
        let mut rate123 = cfg.adaptation_rate;
        rate123[3] = 0.0;
        rate123[4] = 0.0;
        let step123 = adaptation_step(&g, gamma0, &tau, &rate123, &adaptation, ts);
        let next123 = project(&g, &step123, gmin, gmax);
        // Ṗvdc with the model's velocity derivative x̂̇2, or the measured one.
        let x2_hat_dot = if cfg.acceleration_lowpass_hz == 0.0 {
            -g[0] * x1m - g[1] * x2 + g[2] * pv
        } else if finite {
            self.acceleration.step(x2, ts)
        } else {
            self.acceleration.value_dps2
        };
        let mut pvdc_rate = dp.dpvd_dx1 * x2 + dp.dpvd_dx2 * x2_hat_dot + dp.dpvd_dt;
        if cfg.adaptation_in_pvdc_rate {
            for j in 0..3 {
                pvdc_rate += dp.dpvd_dgamma[j] * (next123[j] - g[j]) / ts;
            }
        }
        let rate_demand = pvdc_rate - g[2] * dp.s1 / cfg.w2;
        let rho = rate_demand - cfg.k2 * s2;

        let mut trace = ArcTrace {
            desired: dp,
            pvdc_rate_kpa_s: pvdc_rate,
            rho_kpa_s: rho,
            flow_kpa_s: 0.0,
            law: None,
            tau: [0.0; 5],
            adaptation,
        };
        if !finite {
            return (self.safe_output(), trace);
        }

        // Mode and f.
        let mode = self.selector.step(&ModeInput {
            rho_kpa_s: rho,
            ref_rate_dps: r.rate_dps,
            error_deg: x1 - r.angle_deg,
        });
        let mut out = ControlOutput {
            duty: [0.0, 0.0],
            mode,
            desired_pressure_kpa: dp.pvd,
            s1: dp.s1,
            s2,
            gamma_hat: g,
        };
        let Some(valve) = mode.valve_index() else {
            // Hold: both valves closed, adaptation frozen.
            return (out, trace);
        };
        let f = clamp_flow(
            full_open_rate_kpa_s(mode, pv, input.supply_kpa, &self.model),
            mode,
            cfg.f_min_kpa_s,
        );
        let law = duty_law(
            f,
            rate_demand,
            s2,
            phi_c123,
            &g,
            &cfg.step_two(),
            &self.model,
        );
        let mut u = law.uid.clamp(0.0, 1.0);
        if cfg.min_pulse {
            u = min_pulse(u, self.model.udz, self.model.u_min);
        }
        if !u.is_finite() {
            return (self.safe_output(), trace);
        }
        out.duty[valve] = u;
        // τ4,5 and the projected update.
        tau[3] = cfg.w2 * law.phi_c[3] * s2;
        tau[4] = cfg.w2 * law.phi_c[4] * s2;
        let step = adaptation_step(&g, gamma0, &tau, &cfg.adaptation_rate, &adaptation, ts);
        self.gamma_hat = project(&g, &step, gmin, gmax);
        trace.flow_kpa_s = f;
        trace.law = Some(law);
        trace.tau = tau;
        (out, trace)
    }
}

impl Controller for Arc {
    fn step(&mut self, input: &ControlInput) -> ControlOutput {
        self.step_traced(input).0
    }

    fn name(&self) -> &'static str {
        self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mode;
    use crate::model::tests::{a_priori_model, gamma4_truth};

    /// A smooth θd(t) = 40 + 15 sin(1.7 t) + 4 cos(3.1 t) and its first three derivatives.
    fn smooth_reference(t: f64) -> Reference {
        let (a, b, wa, wb) = (15.0, 4.0, 1.7, 3.1);
        Reference {
            angle_deg: 40.0 + a * (wa * t).sin() + b * (wb * t).cos(),
            rate_dps: a * wa * (wa * t).cos() - b * wb * (wb * t).sin(),
            accel_dps2: -a * wa * wa * (wa * t).sin() - b * wb * wb * (wb * t).cos(),
            jerk_dps3: -a * wa.powi(3) * (wa * t).cos() + b * wb.powi(3) * (wb * t).sin(),
        }
    }

    fn model_with_offset() -> ControllerModel {
        ControllerModel {
            offset_deg: 1.3,
            ..a_priori_model()
        }
    }

    fn assert_close(name: &str, analytic: f64, numeric: f64, scale: f64) {
        let tol = 1e-6 * analytic.abs().max(numeric.abs()).max(1e-3 * scale);
        assert!(
            (analytic - numeric).abs() <= tol,
            "{name}: analytic {analytic:e} vs finite difference {numeric:e} (tol {tol:e})"
        );
    }

    #[test]
    fn desired_pressure_matches_hand_computation() {
        // A point small enough to compute by hand. Model: γ̂ = (400, 28, 360), γ3min = 252,
        // γM = (240, 16.8, 216); gains KS1 = K1 = 10, ε1 = 1e7, δ1 = 1; d = 0.
        let cfg = ArcConfig::default();
        let m = a_priori_model();
        let g = m.gamma_nominal;
        let r = Reference {
            angle_deg: 30.0,
            rate_dps: 10.0,
            accel_dps2: -5.0,
            jerk_dps3: 2.0,
        };
        let dp = desired_pressure(31.0, 12.0, &r, &g, &cfg, &m);
        // e = 1, ė = 2, S1 = 2 + 10 = 12; w = 10·2 + 5 = 25.
        assert!((dp.s1 - 12.0).abs() < 1e-12);
        // Pvda = (400·31 + 28·12 − 25)/360 = 12711/360 = 35.308333…
        assert!((dp.pvda - 12_711.0 / 360.0).abs() < 1e-12);
        // h1² = 3[(240·31)² + (16.8·12)² + (216·35.308333)²] + 1
        //     = 3[55353600 + 40642.56 + 58165027.56] + 1 = 340677811.36
        let h1 = 3.0
            * ((240.0f64 * 31.0).powi(2)
                + (16.8f64 * 12.0).powi(2)
                + (216.0 * 12_711.0 / 360.0f64).powi(2))
            + 1.0;
        assert!((h1 - 340_677_811.36).abs() < 1e-3, "{h1}");
        assert!((dp.h1_sq - h1).abs() < 1e-6);
        // Pvd = Pvda − (K1 + h1²/(4ε1))·S1/γ3min = 35.308333 − (10 + 8.516945)·12/252 = 34.426574.
        let pvd = 12_711.0 / 360.0 - (10.0 + h1 / 4e7) * 12.0 / 252.0;
        assert!((dp.pvd - pvd).abs() < 1e-12);
        assert!((dp.pvd - 34.426_574).abs() < 1e-6, "{}", dp.pvd);
    }

    #[test]
    fn partials_match_central_finite_differences() {
        let cfg = ArcConfig::default();
        let points = [
            (model_with_offset(), 31.0, 12.0, 0.4, [400.0, 28.0, 360.0]),
            (a_priori_model(), 55.0, -40.0, 2.3, [300.0, 35.0, 260.0]),
            (model_with_offset(), 12.0, 80.0, 5.9, [510.0, 20.0, 460.0]),
            (a_priori_model(), 70.0, 3.0, 9.1, [420.0, 25.0, 300.0]),
        ];
        for (m, x1, x2, t, g3) in points {
            let g = [g3[0], g3[1], g3[2], gamma4_truth(), 0.09 * gamma4_truth()];
            let at = |x1: f64, x2: f64, t: f64, g: &[f64; 5]| {
                desired_pressure(x1, x2, &smooth_reference(t), g, &cfg, &m)
            };
            let dp = at(x1, x2, t, &g);
            let scale = dp.pvd.abs().max(1.0);
            let h = 1e-4;
            let num_x1 = (at(x1 + h, x2, t, &g).pvd - at(x1 - h, x2, t, &g).pvd) / (2.0 * h);
            let num_x2 = (at(x1, x2 + h, t, &g).pvd - at(x1, x2 - h, t, &g).pvd) / (2.0 * h);
            let ht = 1e-5;
            let num_t = (at(x1, x2, t + ht, &g).pvd - at(x1, x2, t - ht, &g).pvd) / (2.0 * ht);
            assert_close("dPvd/dx1", dp.dpvd_dx1, num_x1, scale);
            assert_close("dPvd/dx2", dp.dpvd_dx2, num_x2, scale);
            assert_close("dPvd/dt", dp.dpvd_dt, num_t, scale);
            for j in 0..3 {
                let hg = 1e-4 * g[j];
                let (mut gp, mut gm) = (g, g);
                gp[j] += hg;
                gm[j] -= hg;
                let num = (at(x1, x2, t, &gp).pvd - at(x1, x2, t, &gm).pvd) / (2.0 * hg);
                assert_close(
                    &format!("dPvd/dγ{}", j + 1),
                    dp.dpvd_dgamma[j],
                    num,
                    scale / g[j],
                );
            }
        }
    }

    #[test]
    fn duty_law_matches_hand_computation() {
        let m = a_priori_model();
        let g = m.gamma_nominal;
        let g4 = gamma4_truth();
        let gains = StepTwoGains {
            k2: 10.0,
            eps2: 1e5,
            delta2: 1.0,
        };
        // Charging with f = 280 kPa/s, demand q = 50 kPa/s, S2 = −2 kPa, φc1..3 = (1, −2, 3).
        let f = 280.0;
        let law = duty_law(f, 50.0, -2.0, [1.0, -2.0, 3.0], &g, &gains, &m);
        let uida = (0.09 * g4 * f + 50.0) / (g4 * f);
        assert!((law.uida - uida).abs() < 1e-12);
        // uids1 = −10·(−2)/(0.6 γ4 · 280).
        assert!((law.uids1 - 20.0 / (0.6 * g4 * f)).abs() < 1e-12);
        let gm = m.gamma_range();
        let h2 = 1.0 + gm[0] * 1.0 + gm[1] * 2.0 + gm[2] * 3.0 + gm[3] * (f * uida) + gm[4] * f;
        assert!((law.h2 - h2).abs() < 1e-9);
        assert!((law.uids2 - h2 * h2 * 2.0 / (4e5 * 0.6 * g4 * f)).abs() < 1e-12);
        assert!((law.uid - (law.uida + law.uids1 + law.uids2)).abs() < 1e-15);
        // Exhausting (f < 0): a pressure above the desired one (S2 > 0) opens the exhaust more.
        let ex = duty_law(-140.0, -30.0, 2.0, [0.0; 3], &g, &gains, &m);
        assert!(ex.uids1 > 0.0 && ex.uids2 > 0.0);
        assert!((ex.uida - (0.09 + 30.0 / (g4 * 140.0))).abs() < 1e-12);
    }

    #[test]
    fn robust_terms_satisfy_conditions_i_and_ii() {
        // SPEC §7.4: (i) S1·Pvds2 ≤ 0 and S2·f·uids2 ≤ 0; (ii) for every γ in Ωγ,
        // S1(γ3 Pvds2 − φbᵀγ̃b) ≤ ε1 and S2(γ4 f uids2 − φcᵀγ̃) ≤ ε2, on a grid of states and
        // on the corners of Ωγ (where φᵀγ̃ is extremal).
        let cfg = ArcConfig::default();
        let m = a_priori_model();
        let gains = cfg.step_two();
        let g = m.gamma_nominal;
        let mut worst1 = f64::NEG_INFINITY;
        let mut worst2 = f64::NEG_INFINITY;
        for &x1 in &[0.0, 20.0, 60.0, 90.0] {
            for &x2 in &[-100.0, 0.0, 50.0] {
                for &s1_shift in &[-300.0, -1.0, 0.5, 100.0] {
                    let r = Reference {
                        angle_deg: x1 - s1_shift / 20.0,
                        rate_dps: x2 - s1_shift / 2.0,
                        accel_dps2: 10.0,
                        jerk_dps3: 0.0,
                    };
                    let dp = desired_pressure(x1, x2, &r, &g, &cfg, &m);
                    let pvds2 = -(dp.h1_sq) * dp.s1 / (4.0 * cfg.eps1 * m.gamma_min[2]);
                    assert!(dp.s1 * pvds2 <= 0.0);
                    let phi_b = [-x1, -x2, dp.pvda];
                    for &f in &[407.0, 14.0, -210.0, -1.4] {
                        for &s2 in &[-20.0, -0.3, 0.7, 15.0] {
                            let phi = [
                                dp.dpvd_dx2 * x1,
                                dp.dpvd_dx2 * x2,
                                dp.s1 / cfg.w2 - dp.dpvd_dx2 * 40.0,
                            ];
                            let law = duty_law(f, 30.0, s2, phi, &g, &gains, &m);
                            assert!(s2 * f * law.uids2 <= 0.0);
                            for corner in 0..32u32 {
                                let mut gamma = [0.0; 5];
                                for j in 0..5 {
                                    gamma[j] = if corner & (1 << j) == 0 {
                                        m.gamma_min[j]
                                    } else {
                                        m.gamma_max[j]
                                    };
                                }
                                let mut b = 0.0;
                                for j in 0..3 {
                                    b += phi_b[j] * (g[j] - gamma[j]);
                                }
                                worst1 = worst1.max(dp.s1 * (gamma[2] * pvds2 - b));
                                let mut c = 0.0;
                                for j in 0..5 {
                                    c += law.phi_c[j] * (g[j] - gamma[j]);
                                }
                                worst2 = worst2.max(s2 * (gamma[3] * f * law.uids2 - c));
                            }
                        }
                    }
                }
            }
        }
        assert!(worst1 <= cfg.eps1, "condition (ii) step 1: {worst1:e} > ε1");
        assert!(worst2 <= cfg.eps2, "condition (ii) step 2: {worst2:e} > ε2");
    }

    fn input(x1: f64, x2: f64, pv: f64, r: Reference) -> ControlInput {
        ControlInput {
            time_s: 0.0,
            angle_deg: x1,
            rate_dps: x2,
            pressure_kpa: pv,
            supply_kpa: 250.0,
            reference: r,
        }
    }

    fn still(angle: f64) -> Reference {
        Reference {
            angle_deg: angle,
            ..Reference::default()
        }
    }

    #[test]
    fn below_the_reference_charges_above_it_exhausts() {
        let m = a_priori_model();
        let mut arc = Arc::new(ArcConfig::default(), m.clone(), 0.005).unwrap();
        // Static equilibrium at 40°: Pv = a0/b0·40 = 44.4 kPa. At 30° with that pressure the
        // controller must charge.
        let out = arc.step(&input(30.0, 0.0, 33.3, still(40.0)));
        assert_eq!(out.mode, Mode::Charge);
        assert!(
            out.duty[0] >= m.u_min && out.duty[1] == 0.0,
            "{:?}",
            out.duty
        );
        let mut arc = Arc::new(ArcConfig::default(), m.clone(), 0.005).unwrap();
        let out = arc.step(&input(50.0, 0.0, 55.6, still(40.0)));
        assert_eq!(out.mode, Mode::Exhaust);
        assert!(
            out.duty[1] >= m.u_min && out.duty[0] == 0.0,
            "{:?}",
            out.duty
        );
        // On the reference at equilibrium: ρ = 0, Hold, nothing moves.
        let mut arc = Arc::new(ArcConfig::default(), m, 0.005).unwrap();
        let out = arc.step(&input(40.0, 0.0, 400.0 / 360.0 * 40.0, still(40.0)));
        assert_eq!(out.mode, Mode::Hold);
        assert_eq!(out.duty, [0.0, 0.0]);
        assert!(
            out.s1.abs() < 1e-12 && out.s2.abs() < 1e-9,
            "{} {}",
            out.s1,
            out.s2
        );
    }

    #[test]
    fn adaptation_is_projected_frozen_in_hold_and_off_for_smc() {
        let m = a_priori_model();
        let big = ArcConfig {
            adaptation_rate: [1e3, 1e3, 1e3, 1e9, 1e9],
            ..ArcConfig::default()
        };
        let mut arc = Arc::new(big, m.clone(), 0.005).unwrap();
        assert_eq!(arc.name(), "ARC");
        for k in 0..200 {
            let x1 = 40.0 + 20.0 * (k as f64 * 0.05).sin();
            let (out, trace) = arc.step_traced(&input(x1, 30.0, 20.0, still(40.0)));
            let g = arc.gamma_hat();
            for j in 0..5 {
                assert!(g[j] >= m.gamma_min[j] && g[j] <= m.gamma_max[j]);
            }
            if out.mode == Mode::Hold {
                assert_eq!(g, out.gamma_hat, "γ̂ must be frozen in Hold");
                assert_eq!(trace.tau, [0.0; 5]);
            }
        }
        let mut smc = Arc::smc(ArcConfig::default(), m.clone(), 0.005).unwrap();
        assert_eq!(smc.name(), "SMC");
        for k in 0..50 {
            smc.step(&input(30.0 + k as f64, 5.0, 30.0, still(40.0)));
        }
        assert_eq!(smc.gamma_hat(), m.gamma_nominal);
    }

    #[test]
    fn pvdc_rate_carries_the_estimate_rate_only_when_configured() {
        // Two controllers in the same state, one without ∂Pvd/∂γ̂·γ̂̇ in Ṗvdc: their Ṗvdc differs
        // by exactly that term, computed from the step's own γ̂ change, and the first step's
        // desired pressure (which Ṗvdc does not enter) is the same.
        let m = a_priori_model();
        let cfg = ArcConfig {
            adaptation_rate: [1e-2, 1e-3, 1e-2, 0.0, 0.0],
            ..ArcConfig::default()
        };
        let off = ArcConfig {
            adaptation_in_pvdc_rate: false,
            ..cfg.clone()
        };
        let mut with = Arc::new(cfg, m.clone(), 0.005).unwrap();
        let mut without = Arc::new(off, m, 0.005).unwrap();
        let mut differed = false;
        for k in 0..40 {
            let g = with.gamma_hat();
            let (out, a) = with.step_traced(&wandering(k));
            let (_, b) = without.step_traced(&wandering(k));
            assert_eq!(a.desired.pvd, b.desired.pvd, "step {k}");
            let next = [
                with.gamma_hat()[0],
                with.gamma_hat()[1],
                with.gamma_hat()[2],
            ];
            let term: f64 = (0..3)
                .map(|j| a.desired.dpvd_dgamma[j] * (next[j] - g[j]) / 0.005)
                .sum();
            // In Hold γ̂ is frozen but Ṗvdc (which chose Hold) saw the step-1 update: compare
            // where the update was kept.
            if out.mode == Mode::Hold {
                assert_eq!(with.gamma_hat(), g);
                without.gamma_hat = with.gamma_hat;
                continue;
            }
            let expected = b.pvdc_rate_kpa_s + term;
            assert!(
                (a.pvdc_rate_kpa_s - expected).abs() <= 1e-9 * expected.abs().max(1.0),
                "step {k}: {} vs {expected}",
                a.pvdc_rate_kpa_s
            );
            differed |= term.abs() > 1e-6;
            // Keep both in the same state: copy the estimate over.
            without.gamma_hat = with.gamma_hat;
        }
        assert!(differed, "the estimate never moved: the test shows nothing");
    }

    #[test]
    fn the_rate_derivative_filter_starts_at_zero_and_settles_on_a_constant_acceleration() {
        let ts = 0.005;
        let mut d = RateDerivative::new(10.0, ts);
        assert_eq!(d.step(3.0, ts), 0.0, "no difference on the first sample");
        // Rate ramping at 100 deg/s²: the first-order filter approaches 100 geometrically.
        let mut last = 0.0;
        for k in 1..400 {
            last = d.step(3.0 + 100.0 * ts * k as f64, ts);
        }
        assert!((last - 100.0).abs() < 1e-6, "{last}");
        d.reset();
        assert_eq!(d.step(50.0, ts), 0.0);
    }

    #[test]
    fn pvdc_rate_takes_the_measured_acceleration_when_configured() {
        // SMC (no γ̂ term): Ṗvdc = ∂Pvd/∂x1·x2 + ∂Pvd/∂x2·ẋ2 + ∂Pvd/∂t, with ẋ2 the filtered
        // difference of the measured rate instead of the model's x̂̇2.
        let m = a_priori_model();
        let ts = 0.005;
        let cfg = ArcConfig {
            acceleration_lowpass_hz: 8.0,
            ..ArcConfig::smc_default()
        };
        let mut smc = Arc::new(cfg, m.clone(), ts).unwrap();
        let mut filter = RateDerivative::new(8.0, ts);
        let mut model_based = Arc::new(ArcConfig::smc_default(), m.clone(), ts).unwrap();
        let mut differed = false;
        for k in 0..60 {
            let input = wandering(k);
            let (_, trace) = smc.step_traced(&input);
            let accel = filter.step(input.rate_dps, ts);
            let dp = &trace.desired;
            let expected = dp.dpvd_dx1 * input.rate_dps + dp.dpvd_dx2 * accel + dp.dpvd_dt;
            assert!(
                (trace.pvdc_rate_kpa_s - expected).abs() <= 1e-9 * expected.abs().max(1.0),
                "sample {k}: {} vs {expected}",
                trace.pvdc_rate_kpa_s
            );
            let (_, base) = model_based.step_traced(&input);
            differed |= (base.pvdc_rate_kpa_s - trace.pvdc_rate_kpa_s).abs() > 1e-6;
        }
        assert!(
            differed,
            "the measured and the model's acceleration never differed"
        );
    }

    #[test]
    fn the_acceleration_corner_must_be_below_nyquist() {
        let m = a_priori_model();
        for (hz, field) in [
            (100.0, "acceleration_lowpass_hz"),
            (-1.0, "acceleration_lowpass_hz"),
        ] {
            let cfg = ArcConfig {
                acceleration_lowpass_hz: hz,
                ..ArcConfig::default()
            };
            match Arc::new(cfg, m.clone(), 0.005) {
                Err(ControlError::Config(e)) => assert_eq!(e.field, field, "{hz}"),
                other => panic!("{hz} Hz accepted: {other:?}"),
            }
        }
        let ok = ArcConfig {
            acceleration_lowpass_hz: 99.0,
            ..ArcConfig::default()
        };
        assert!(Arc::new(ok, m, 0.005).is_ok());
    }

    /// A wandering angle around a still reference: the valves work, the error is never 0.
    fn wandering(k: usize) -> ControlInput {
        let t = k as f64 * 0.005;
        let angle = 40.0 + 8.0 * (1.3 * t).sin();
        // About the static pressure of that angle (γ1/γ3·x1), with a slower wobble.
        let pressure = 400.0 / 360.0 * angle + 1.5 * (0.7 * t).sin();
        input(angle, 10.4 * (1.3 * t).cos(), pressure, still(40.0))
    }

    fn with_drift(drift: DriftConfig) -> Arc {
        let cfg = ArcConfig {
            adaptation_rate: [1e-3, 1e-4, 1e-3, 0.0, 0.0],
            drift,
            ..ArcConfig::default()
        };
        Arc::new(cfg, a_priori_model(), 0.005).unwrap()
    }

    #[test]
    fn a_gradient_shut_by_dead_zone_or_gate_is_exactly_smc() {
        // A dead zone wider than every |S|, or an excitation bar no regressor reaches: γ̂ never
        // moves, and every output equals SMC's with the same gains, bit for bit.
        let m = a_priori_model();
        let shut = [
            DriftConfig {
                dead_zone_dps: 1e12,
                ..DriftConfig::default()
            },
            DriftConfig {
                excitation_window_s: 1.0,
                excitation_min: 1.0,
                ..DriftConfig::default()
            },
        ];
        for drift in shut {
            let mut arc = with_drift(drift);
            let mut smc = Arc::smc(arc.config().clone(), m.clone(), 0.005).unwrap();
            let mut moved = 0;
            for k in 0..2000 {
                let (a, trace) = arc.step_traced(&wandering(k));
                let s = smc.step(&wandering(k));
                assert_eq!(a, s, "sample {k}, {drift:?}");
                assert_eq!(trace.adaptation.gain, 0.0);
                assert!((0.0..=1.0).contains(&trace.adaptation.excitation));
                moved += usize::from(a.mode != Mode::Hold);
            }
            assert!(
                moved > 500,
                "the loop must work for the test to mean something"
            );
            assert_eq!(arc.gamma_hat(), m.gamma_nominal);
        }
    }

    #[test]
    fn the_dead_zone_adapts_only_outside_it() {
        let mut arc = with_drift(DriftConfig {
            dead_zone_dps: 90.0,
            ..DriftConfig::default()
        });
        let (mut inside, mut outside, mut moved) = (0, 0, 0);
        for k in 0..2000 {
            let before = arc.gamma_hat();
            let (out, trace) = arc.step_traced(&wandering(k));
            if trace.adaptation.s_norm_dps <= 90.0 {
                assert_eq!(trace.adaptation.gain, 0.0);
                assert_eq!(
                    arc.gamma_hat(),
                    before,
                    "sample {k}: |S| within the dead zone"
                );
                inside += 1;
            } else if out.mode != Mode::Hold {
                assert!(trace.adaptation.gain > 0.0 && trace.adaptation.gain < 1.0);
                outside += 1;
                moved += usize::from(arc.gamma_hat() != before);
            }
        }
        assert!(inside > 100 && outside > 100, "{inside} / {outside}");
        assert!(moved > outside / 2, "{moved} of {outside}");
    }

    #[test]
    fn sigma_modification_keeps_gamma_near_nominal_and_in_bounds() {
        let m = a_priori_model();
        let deviation = |arc: &Arc| {
            let g = arc.gamma_hat();
            (0..3)
                .map(|j| ((g[j] - m.gamma_nominal[j]) / m.gamma_range()[j]).abs())
                .fold(0.0, f64::max)
        };
        let mut plain = with_drift(DriftConfig::default());
        let mut leaky = with_drift(DriftConfig {
            sigma_per_s: 1.0,
            ..DriftConfig::default()
        });
        let (mut worst_plain, mut worst_leaky) = (0.0f64, 0.0f64);
        for k in 0..4000 {
            plain.step(&wandering(k));
            let (_, trace) = leaky.step_traced(&wandering(k));
            assert_eq!(trace.adaptation.leak_per_s, [1.0; 5]);
            let g = leaky.gamma_hat();
            for j in 0..5 {
                assert!(g[j] >= m.gamma_min[j] && g[j] <= m.gamma_max[j]);
            }
            worst_plain = worst_plain.max(deviation(&plain));
            worst_leaky = worst_leaky.max(deviation(&leaky));
        }
        assert!(
            worst_leaky < 0.2 * worst_plain,
            "σ-modification: {worst_leaky} of Ωγ's width, plain {worst_plain}"
        );
        assert_eq!(leaky.gamma_hat()[3..], m.gamma_nominal[3..]);
    }

    #[test]
    fn one_adaptation_step_is_ts_gamma_tau() {
        let m = a_priori_model();
        let cfg = ArcConfig::default();
        let mut arc = Arc::new(cfg.clone(), m.clone(), 0.005).unwrap();
        let (out, trace) = arc.step_traced(&input(30.0, 0.0, 33.3, still(40.0)));
        assert_eq!(out.mode, Mode::Charge);
        let dp = trace.desired;
        let s2 = 33.3 - dp.pvd;
        // τ1 = −x1·S1 + w2·(∂Pvd/∂x2·x1)·S2.
        let tau1 = -30.0 * dp.s1 + cfg.w2 * dp.dpvd_dx2 * 30.0 * s2;
        assert!((trace.tau[0] - tau1).abs() < 1e-9 * tau1.abs());
        let g1 = m.gamma_nominal[0] + 0.005 * 0.005 * tau1;
        assert!(
            (arc.gamma_hat()[0] - g1).abs() < 1e-12,
            "{} vs {g1}",
            arc.gamma_hat()[0]
        );
        assert_eq!(arc.gamma_hat()[1..], m.gamma_nominal[1..]);
    }

    #[test]
    fn non_finite_input_gives_the_safe_output() {
        let m = a_priori_model();
        let mut arc = Arc::new(ArcConfig::default(), m.clone(), 0.005).unwrap();
        let out = arc.step(&input(f64::NAN, 0.0, 30.0, still(40.0)));
        assert_eq!(out.mode, Mode::Hold);
        assert_eq!(out.duty, [0.0, 0.0]);
        assert_eq!(arc.gamma_hat(), m.gamma_nominal);
        let out = arc.step(&input(30.0, 0.0, f64::INFINITY, still(40.0)));
        assert_eq!(out.duty, [0.0, 0.0]);
    }

    #[test]
    fn construction_validates() {
        let m = a_priori_model();
        let bad = ArcConfig {
            eps1: 0.0,
            ..ArcConfig::default()
        };
        assert!(
            matches!(Arc::new(bad, m.clone(), 0.005), Err(ControlError::Config(e)) if e.field == "eps1")
        );
        let bad = ArcConfig {
            adaptation_rate: [0.0, -1.0, 0.0, 0.0, 0.0],
            ..ArcConfig::default()
        };
        assert!(
            matches!(Arc::new(bad, m.clone(), 0.005), Err(ControlError::Config(e)) if e.field == "adaptation_rate[1]")
        );
        assert!(matches!(
            Arc::new(ArcConfig::default(), m, 0.0),
            Err(ControlError::SampleTime(_))
        ));
    }
}

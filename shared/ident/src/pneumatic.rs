//! The valves and the chamber from measured pressure alone (docs/model.md §2.5).
//!
//! With a valve fully open, Eq. 5 (constant volume) and Eq. 6 give the chamber's pressure rate
//!
//! ```text
//! dPv/dt = R·T·Cf·Av/(Sp·V) · φ(Ps, P, T) = κ·φ(Ps, P, T)
//! ```
//!
//! where φ is Eq. 6's mass flow with Cf·Av factored out ([`unit_area_flow`], kg/(s·m²)): it is
//! known from the measured supply and chamber pressures and the temperature. The pressure alone
//! identifies only the lumped κ = R·T·Cf·Av/(Sp·V) (kPa·m²/kg): Cf·Av and V enter as their
//! ratio and cannot be told apart, and a temperature other than the true one moves κ by
//! √(T/T_true) while κ·φ stays right — so whoever uses κ must evaluate φ at the same T.
//!
//! Under 60 Hz PWM at duty u the valve is open the fraction v(u) of every carrier period, so
//! over a whole number of periods ΔP = κ·v(u)·∫φ dt: a run at fixed duty gives κ·v(u)
//! ([`run_rate`]), a full-open run gives κ, and their ratio is v(u) ([`condition_curve`]), the
//! points Eq. 8's fit ([`crate::fit_valve_curve_with`]) takes. κ over several pressure
//! conditions becomes a nominal value with an interval ([`combine_kappa`]).
//!
//! Alignment: the control samples (200 Hz) and the carrier edges (60 Hz) meet every
//! `period_samples` samples (10: three carrier periods). A run starts on such a sample (the
//! first carrier edge at the new duty); from then on the valve's open/closed pattern repeats
//! every `period_samples`. [`run_rate`] therefore compares samples `period_samples·m` apart,
//! once for each of the `period_samples` phases j = 1..=period_samples (j ≥ 1 leaves out the
//! opening delay of the first pulse, which a full-open run has only once): every such pair
//! spans exactly 3m carrier periods of the pattern, and the phases' spread is the estimate's
//! own noise.

use frsba_physics::{PA_PA, abs_pa_from_gauge_kpa, qme};
use serde::{Deserialize, Serialize};

use crate::IdentError;

/// Which valve a run drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Valve {
    /// Supply → chamber.
    Charge,
    /// Chamber → atmosphere.
    Exhaust,
}

impl Valve {
    /// Index of the valve in every `[_; 2]` of the control stack (0 charging, 1 exhaust).
    pub fn index(self) -> usize {
        match self {
            Valve::Charge => 0,
            Valve::Exhaust => 1,
        }
    }

    /// The valve of index 0 (charging) or 1 (exhaust).
    pub fn from_index(index: usize) -> Option<Self> {
        match index {
            0 => Some(Valve::Charge),
            1 => Some(Valve::Exhaust),
            _ => None,
        }
    }

    /// +1 for the charging valve (pressure rises), −1 for the exhaust.
    fn direction(self) -> f64 {
        match self {
            Valve::Charge => 1.0,
            Valve::Exhaust => -1.0,
        }
    }
}

/// Eq. 6's mass flow through the fully open `valve` per unit of Cf·Av, kg/(s·m²), from the
/// chamber and supply pressures (kPa gauge) at `temperature_k`: κ·φ is the pressure rate.
#[inline]
pub fn unit_area_flow(valve: Valve, chamber_kpa: f64, supply_kpa: f64, temperature_k: f64) -> f64 {
    let chamber_pa = abs_pa_from_gauge_kpa(chamber_kpa);
    match valve {
        Valve::Charge => qme(
            abs_pa_from_gauge_kpa(supply_kpa),
            chamber_pa,
            1.0,
            temperature_k,
        ),
        Valve::Exhaust => qme(chamber_pa, PA_PA, 1.0, temperature_k),
    }
}

/// The measured record of one fixed-duty run.
#[derive(Debug, Clone, Copy)]
pub struct FlowRun<'a> {
    pub valve: Valve,
    /// Chamber pressure readings, kPa gauge, one per control sample from the run's first
    /// sample (a sample on a carrier edge, where the duty was first applied) on.
    pub chamber_kpa: &'a [f64],
    /// Supply pressure readings of the same samples, kPa gauge.
    pub supply_kpa: &'a [f64],
}

/// What one run measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunRate {
    /// κ·v = ΔP/∫φ dt over whole periods, kPa·m²/kg (κ itself for a full-open run).
    pub gain_kpa_m2_kg: f64,
    /// Its standard error from the spread over the phases (noise, quantization and whatever
    /// else the phases disagree on), kPa·m²/kg.
    pub std_err_kpa_m2_kg: f64,
    /// Mean chamber pressure over the samples used, kPa.
    pub mean_chamber_kpa: f64,
    /// Mean pressure change between the paired samples (signed), kPa.
    pub change_kpa: f64,
    /// Samples between the paired samples (`period_samples` × whole blocks).
    pub span_samples: usize,
}

fn check_finite(signal: &'static str, x: &[f64]) -> Result<(), IdentError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(IdentError::NonFinite {
            signal,
            index,
            value: x[index],
        }),
        None => Ok(()),
    }
}

/// Fewest samples [`run_rate`] accepts: the first sample, one block of phases and one block
/// to compare it with.
pub fn min_run_samples(period_samples: usize) -> usize {
    2 * period_samples + 1
}

/// κ·v of one run (module docs): for each phase j = 1..=`period_samples`, the pressure change
/// between samples j and j + L (L = the largest whole number of blocks of `period_samples` that
/// fits) over ∫φ dt between them (trapezoids of φ at the measured pressures, `sample_time_s`
/// apart); the gain is Σ ΔP / Σ ∫φ, its standard error the phases' standard deviation over
/// √(phases).
pub fn run_rate(
    run: &FlowRun,
    sample_time_s: f64,
    period_samples: usize,
    temperature_k: f64,
) -> Result<RunRate, IdentError> {
    let (p, ps) = (run.chamber_kpa, run.supply_kpa);
    if p.len() != ps.len() {
        return Err(IdentError::LengthMismatch {
            input_len: p.len(),
            output_len: ps.len(),
        });
    }
    if !(sample_time_s.is_finite() && sample_time_s > 0.0) {
        return Err(IdentError::InvalidSampleTime {
            ts_s: sample_time_s,
        });
    }
    if period_samples == 0 {
        return Err(IdentError::FlowRun {
            reason: "period_samples must be at least 1".into(),
        });
    }
    let needed = min_run_samples(period_samples);
    if p.len() < needed {
        return Err(IdentError::TooShort {
            samples: p.len(),
            needed,
        });
    }
    check_finite("chamber_kpa", p)?;
    check_finite("supply_kpa", ps)?;
    let span = period_samples * ((p.len() - 1 - period_samples) / period_samples);
    let phi: Vec<f64> = p
        .iter()
        .zip(ps)
        .map(|(&c, &s)| unit_area_flow(run.valve, c, s, temperature_k))
        .collect();
    // Running trapezoid integral of φ: integral[i] = ∫ from sample 0 to sample i.
    let mut integral = Vec::with_capacity(phi.len());
    let mut acc = 0.0;
    integral.push(0.0);
    for w in phi.windows(2) {
        acc += 0.5 * (w[0] + w[1]) * sample_time_s;
        integral.push(acc);
    }
    let direction = run.valve.direction();
    let (mut sum_dp, mut sum_phi) = (0.0, 0.0);
    let mut gains = Vec::with_capacity(period_samples);
    for j in 1..=period_samples {
        let dp = direction * (p[j + span] - p[j]);
        let phi_dt = integral[j + span] - integral[j];
        sum_dp += dp;
        sum_phi += phi_dt;
        gains.push(dp / phi_dt);
    }
    if !(sum_phi.is_finite() && sum_phi > 0.0) {
        return Err(IdentError::FlowRun {
            reason: format!(
                "no flow is possible through the {:?} valve at these pressures (∫φ dt = \
                 {sum_phi}): the chamber sits at the supply or at the atmosphere",
                run.valve
            ),
        });
    }
    let gain = sum_dp / sum_phi;
    let n = gains.len() as f64;
    let mean = gains.iter().sum::<f64>() / n;
    let var = if gains.len() > 1 {
        gains.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    let used = &p[1..=period_samples + span];
    Ok(RunRate {
        gain_kpa_m2_kg: gain,
        std_err_kpa_m2_kg: (var / n).sqrt(),
        mean_chamber_kpa: used.iter().sum::<f64>() / used.len() as f64,
        change_kpa: direction * sum_dp / n,
        span_samples: span,
    })
}

/// One valve at one pressure condition: the full-open run and the virtual duties.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionCurve {
    /// The run at duty 1: κ of this condition.
    pub full_open: RunRate,
    /// (commanded duty u, virtual duty v = κ·v(u)/κ) of every run, in the order given.
    pub points: Vec<(f64, f64)>,
}

/// The virtual duties of one condition's runs (`(duty, rate)` pairs, one of them at duty 1).
pub fn condition_curve(runs: &[(f64, RunRate)]) -> Result<ConditionCurve, IdentError> {
    let full_open = runs
        .iter()
        .rev()
        .find(|(u, _)| *u >= 1.0)
        .map(|(_, r)| *r)
        .ok_or_else(|| IdentError::FlowRun {
            reason: "no run at duty 1: the full-open gain κ is what the duties are divided by"
                .into(),
        })?;
    let kappa = full_open.gain_kpa_m2_kg;
    if !(kappa.is_finite() && kappa > 0.0) {
        return Err(IdentError::FlowRun {
            reason: format!(
                "the full-open run's gain is {kappa} kPa·m²/kg: the valve passed no air \
                 (pressure change {} kPa)",
                full_open.change_kpa
            ),
        });
    }
    Ok(ConditionCurve {
        full_open,
        points: runs
            .iter()
            .map(|(u, r)| (*u, r.gain_kpa_m2_kg / kappa))
            .collect(),
    })
}

/// κ of one valve over its pressure conditions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KappaEstimate {
    /// Mean over the conditions, kPa·m²/kg.
    pub nominal: f64,
    /// The smallest condition's value less `interval_sigmas` of its standard error.
    pub min: f64,
    /// The largest condition's value plus `interval_sigmas` of its standard error.
    pub max: f64,
    /// Conditions combined.
    pub conditions: usize,
}

/// κ of one valve from its full-open runs at several conditions: the mean, and an interval
/// that holds every condition's value widened by `interval_sigmas` of its own standard error
/// — the spread over the conditions (what κ does across the pressures the controller will
/// meet) and the noise of each.
pub fn combine_kappa(
    full_open: &[RunRate],
    interval_sigmas: f64,
) -> Result<KappaEstimate, IdentError> {
    if full_open.is_empty() {
        return Err(IdentError::NoConditions);
    }
    if !(interval_sigmas.is_finite() && interval_sigmas >= 0.0) {
        return Err(IdentError::FlowRun {
            reason: format!("interval_sigmas = {interval_sigmas} must be a finite number >= 0"),
        });
    }
    for (i, r) in full_open.iter().enumerate() {
        let k = r.gain_kpa_m2_kg;
        if !(k.is_finite() && k > 0.0 && r.std_err_kpa_m2_kg.is_finite()) {
            return Err(IdentError::FlowRun {
                reason: format!(
                    "condition {i}: full-open gain {k} kPa·m²/kg (standard error {}) must be a \
                     finite number > 0",
                    r.std_err_kpa_m2_kg
                ),
            });
        }
    }
    let n = full_open.len() as f64;
    let nominal = full_open.iter().map(|r| r.gain_kpa_m2_kg).sum::<f64>() / n;
    let lo = |r: &RunRate| r.gain_kpa_m2_kg - interval_sigmas * r.std_err_kpa_m2_kg;
    let hi = |r: &RunRate| r.gain_kpa_m2_kg + interval_sigmas * r.std_err_kpa_m2_kg;
    let min = full_open.iter().map(lo).fold(f64::INFINITY, f64::min);
    let max = full_open.iter().map(hi).fold(f64::NEG_INFINITY, f64::max);
    Ok(KappaEstimate {
        // Rounding can put the mean of equal values an ulp outside them.
        nominal: nominal.clamp(min, max),
        min,
        max,
        conditions: full_open.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_physics::{R_AIR, SP};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    const TS: f64 = 0.005;
    const T_K: f64 = 293.15;
    const PERIOD: usize = 10;
    const CARRIER_S: f64 = 1.0 / 60.0;

    /// κ of the default plant's valves: 287·293.15·3.5e-7/(1000·60e-6) = 0.49078 kPa·m²/kg.
    fn kappa_truth() -> f64 {
        R_AIR * T_K * 3.5e-7 / (SP * 60e-6)
    }

    /// A constant-volume chamber under one valve that is open the fraction `v` of each
    /// carrier period (from `t_open` after each edge), integrated with 1 µs Euler steps and
    /// sampled every 5 ms from t = 0 (a carrier edge); supply 250 kPa + `ripple`·sin(t).
    fn chamber(valve: Valve, p0_kpa: f64, v: f64, t_open: f64, samples: usize) -> Vec<f64> {
        let dt = 1e-6;
        let per_sample = (TS / dt).round() as usize;
        let mut p = p0_kpa;
        let mut out = vec![p];
        for k in 0..samples - 1 {
            for i in 0..per_sample {
                let t = (k * per_sample + i) as f64 * dt;
                // Open for v·T from t_open after each edge (wrapping into the next period),
                // never before the first opening.
                let phase = (t - t_open).rem_euclid(CARRIER_S);
                let open = t >= t_open && (v >= 1.0 || phase < v * CARRIER_S);
                if open {
                    let phi = unit_area_flow(valve, p, supply(t), T_K);
                    p += valve.direction() * kappa_truth() * phi * dt;
                }
            }
            out.push(p);
        }
        out
    }

    fn supply(t: f64) -> f64 {
        250.0 + 0.5 * (2.0 * std::f64::consts::PI * 0.1 * t).sin()
    }

    fn supplies(n: usize) -> Vec<f64> {
        (0..n).map(|k| supply(k as f64 * TS)).collect()
    }

    fn rate(valve: Valve, p: &[f64], ps: &[f64]) -> RunRate {
        run_rate(
            &FlowRun {
                valve,
                chamber_kpa: p,
                supply_kpa: ps,
            },
            TS,
            PERIOD,
            T_K,
        )
        .unwrap()
    }

    #[test]
    fn unit_area_flow_is_eq_6_per_square_metre() {
        // Choked from 250 kPa: 0.0404184·351325/√293.15 = 829.37 kg/(s·m²); κ·φ = 407 kPa/s.
        let phi = unit_area_flow(Valve::Charge, 0.0, 250.0, T_K);
        assert!((phi * 3.5e-7 - 2.902_8e-4).abs() < 1e-8, "{phi}");
        assert!((kappa_truth() * phi - 407.04).abs() < 0.05);
        assert_eq!(unit_area_flow(Valve::Exhaust, 0.0, 250.0, T_K), 0.0);
        assert_eq!(unit_area_flow(Valve::Charge, 250.0, 250.0, T_K), 0.0);
        assert_eq!(Valve::from_index(1), Some(Valve::Exhaust));
        assert_eq!(Valve::Exhaust.index(), 1);
    }

    /// Full open: κ back within 0.1 % whether the flow is choked (charging from 10 kPa),
    /// subsonic (charging from 90 kPa) or subsonic and falling fast (exhausting from 60 kPa).
    #[test]
    fn a_full_open_run_gives_kappa() {
        for (valve, p0) in [
            (Valve::Charge, 10.0),
            (Valve::Charge, 90.0),
            (Valve::Exhaust, 60.0),
            (Valve::Exhaust, 15.0),
        ] {
            let p = chamber(valve, p0, 1.0, 3e-3, 31);
            let r = rate(valve, &p, &supplies(31));
            assert_eq!(r.span_samples, 20);
            let rel = r.gain_kpa_m2_kg / kappa_truth() - 1.0;
            assert!(rel.abs() < 1e-3, "{valve:?} from {p0}: {rel:e} ({r:?})");
            assert!(r.change_kpa * valve.direction() > 0.0);
        }
    }

    /// Under PWM the pairs span whole carrier periods, so κ·v/κ is the open fraction v at
    /// every duty, whatever the opening delay.
    #[test]
    fn a_pwm_run_gives_the_open_fraction() {
        for &v in &[0.05, 0.3, 0.62, 0.9] {
            for &t_open in &[0.0, 3e-3] {
                let p = chamber(Valve::Charge, 20.0, v, t_open, 61);
                let r = rate(Valve::Charge, &p, &supplies(61));
                let got = r.gain_kpa_m2_kg / kappa_truth();
                assert!((got - v).abs() < 2e-3, "v {v}, t_open {t_open}: {got}");
            }
        }
    }

    /// With 0.2 kPa of reading noise the estimate is within its interval, and its standard
    /// error is what the estimates' spread over noise draws is.
    #[test]
    fn noise_is_in_the_standard_error() {
        let clean = chamber(Valve::Exhaust, 50.0, 1.0, 3e-3, 41);
        let ps = supplies(41);
        let noise = Normal::new(0.0, 0.2).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut gains, mut errs) = (Vec::new(), Vec::new());
        for _ in 0..400 {
            let p: Vec<f64> = clean.iter().map(|x| x + noise.sample(&mut rng)).collect();
            let s: Vec<f64> = ps.iter().map(|x| x + noise.sample(&mut rng)).collect();
            let r = rate(Valve::Exhaust, &p, &s);
            gains.push(r.gain_kpa_m2_kg);
            errs.push(r.std_err_kpa_m2_kg);
        }
        let n = gains.len() as f64;
        let mean = gains.iter().sum::<f64>() / n;
        let sd = (gains.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / n).sqrt();
        let se = errs.iter().sum::<f64>() / n;
        assert!((mean / kappa_truth() - 1.0).abs() < 3.0 * sd / n.sqrt() + 1e-3);
        assert!(
            (se / sd - 1.0).abs() < 0.35,
            "mean std err {se:e} vs spread {sd:e}"
        );
        let inside = gains
            .iter()
            .zip(&errs)
            .filter(|(g, e)| (**g - kappa_truth()).abs() <= 3.0 * **e)
            .count();
        assert!(inside as f64 / n > 0.9, "{inside} of {n} within 3 σ");
    }

    #[test]
    fn virtual_duties_are_gains_over_the_full_open_gain() {
        let run = |gain| RunRate {
            gain_kpa_m2_kg: gain,
            std_err_kpa_m2_kg: 0.001,
            mean_chamber_kpa: 30.0,
            change_kpa: 5.0,
            span_samples: 20,
        };
        let c = condition_curve(&[(0.0, run(0.0)), (0.5, run(0.2)), (1.0, run(0.5))]).unwrap();
        assert_eq!(c.points, vec![(0.0, 0.0), (0.5, 0.4), (1.0, 1.0)]);
        assert_eq!(c.full_open.gain_kpa_m2_kg, 0.5);
        assert!(condition_curve(&[(0.5, run(0.2))]).is_err());
        assert!(condition_curve(&[(1.0, run(0.0))]).is_err());

        let k = combine_kappa(&[run(0.48), run(0.5), run(0.52)], 3.0).unwrap();
        assert!((k.nominal - 0.5).abs() < 1e-12);
        assert!((k.min - 0.477).abs() < 1e-12 && (k.max - 0.523).abs() < 1e-12);
        assert_eq!(k.conditions, 3);
        assert!(matches!(
            combine_kappa(&[], 3.0),
            Err(IdentError::NoConditions)
        ));
        assert!(combine_kappa(&[run(f64::NAN)], 3.0).is_err());
    }

    #[test]
    fn bad_records_are_errors_naming_what_is_wrong() {
        let p = vec![10.0; 21];
        let run = |p: &[f64], ps: &[f64], valve| {
            run_rate(
                &FlowRun {
                    valve,
                    chamber_kpa: p,
                    supply_kpa: ps,
                },
                TS,
                PERIOD,
                T_K,
            )
        };
        assert!(matches!(
            run(&p[..20], &p[..20], Valve::Charge),
            Err(IdentError::TooShort {
                samples: 20,
                needed: 21
            })
        ));
        assert!(matches!(
            run(&p, &p[..20], Valve::Charge),
            Err(IdentError::LengthMismatch { .. })
        ));
        let mut bad = p.clone();
        bad[4] = f64::NAN;
        assert!(matches!(
            run(&bad, &p, Valve::Charge),
            Err(IdentError::NonFinite {
                signal: "chamber_kpa",
                index: 4,
                ..
            })
        ));
        // The chamber at the supply: nothing can flow in.
        let err = run(&p, &p, Valve::Charge).unwrap_err().to_string();
        assert!(err.contains("no flow is possible"), "{err}");
        let atmosphere = vec![0.0; 21];
        assert!(run(&atmosphere, &p, Valve::Exhaust).is_err());
    }
}

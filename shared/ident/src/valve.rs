//! Valve compensation fit (SPEC §2.4, §5; paper Eq. 8 and Fig. 4).
//!
//! Under 60 Hz PWM a valve with opening and closing delays passes the fraction v ("virtual
//! duty") of its full-open flow when commanded the duty u. With pure delays v is 0 below
//! u_min = t_open/T (the valve never opens), jumps to kv(u − udz) with kv = 1,
//! udz = (t_open − t_close)/T over the active range, and jumps to 1 at u_sat = 1 − t_close/T
//! (it never closes). A least-squares line over the whole clamped grid would mix the jumps into
//! kv and udz (≈ 1.12, 0.13 instead of 1, 0.09), so the fit locates u_min and u_sat first and
//! fits only the points strictly between them. Several pressure conditions give several curves;
//! their spread becomes the bounds the controller assumes.

use frsba_config::Validate;
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::options::ValveFitOptions;

/// The compensation law fitted to one pressure condition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValveCurve {
    /// Slope of v over the active range.
    pub kv: f64,
    /// Duty where the fitted line crosses v = 0.
    pub udz: f64,
    /// First grid duty where v exceeds `zero_threshold`.
    pub u_min: f64,
    /// First grid duty where v reaches 1 − `full_threshold` (1 if it never does).
    pub u_sat: f64,
    /// RMS of v − kv(u − udz) over the fitted points.
    pub rms_residual: f64,
    /// Number of grid points fitted.
    pub fit_points: usize,
}

impl ValveCurve {
    /// The fitted law at duty `u`: 0 below u_min, 1 from u_sat on, kv(u − udz) clamped to
    /// [0, 1] between.
    pub fn virtual_duty(&self, u: f64) -> f64 {
        if u < self.u_min {
            0.0
        } else if u >= self.u_sat {
            1.0
        } else {
            (self.kv * (u - self.udz)).clamp(0.0, 1.0)
        }
    }
}

/// Mean and range of one quantity over the pressure conditions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    fn of(values: impl Iterator<Item = f64>) -> Self {
        let (mut sum, mut n, mut min, mut max) = (0.0, 0usize, f64::INFINITY, f64::NEG_INFINITY);
        for v in values {
            sum += v;
            n += 1;
            min = min.min(v);
            max = max.max(v);
        }
        if n == 0 {
            return Self {
                mean: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        Self {
            // Rounding can put the mean of equal values an ulp outside them.
            mean: (sum / n as f64).clamp(min, max),
            min,
            max,
        }
    }
}

/// The compensation over all pressure conditions: means and bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValveCompensation {
    pub kv: Spread,
    pub udz: Spread,
    pub u_min: Spread,
    pub u_sat: Spread,
    /// Number of conditions combined.
    pub conditions: usize,
}

/// Build (u, v) points from measured average mass flows: v = flow / full-open flow.
pub fn virtual_duty_points(
    duty: &[f64],
    flow_kg_s: &[f64],
    full_open_flow_kg_s: f64,
) -> Result<Vec<(f64, f64)>, IdentError> {
    if duty.len() != flow_kg_s.len() {
        return Err(IdentError::LengthMismatch {
            input_len: duty.len(),
            output_len: flow_kg_s.len(),
        });
    }
    if !(full_open_flow_kg_s.is_finite() && full_open_flow_kg_s > 0.0) {
        return Err(IdentError::ValveCurve {
            reason: format!("full-open flow {full_open_flow_kg_s} kg/s must be > 0"),
        });
    }
    Ok(duty
        .iter()
        .zip(flow_kg_s)
        .map(|(&u, &q)| (u, q / full_open_flow_kg_s))
        .collect())
}

/// [`fit_valve_curve_with`] with the default options.
pub fn fit_valve_curve(points: &[(f64, f64)]) -> Result<ValveCurve, IdentError> {
    fit_valve_curve_with(points, &ValveFitOptions::default())
}

/// Fit one condition's (duty u, virtual duty v) points, in any order.
pub fn fit_valve_curve_with(
    points: &[(f64, f64)],
    opts: &ValveFitOptions,
) -> Result<ValveCurve, IdentError> {
    opts.validate()?;
    if let Some((i, &(u, v))) = points
        .iter()
        .enumerate()
        .find(|(_, (u, v))| !(u.is_finite() && v.is_finite()))
    {
        let (signal, value) = if u.is_finite() { ("v", v) } else { ("u", u) };
        return Err(IdentError::NonFinite {
            signal,
            index: i,
            value,
        });
    }
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));

    let i_min = pts
        .iter()
        .position(|&(_, v)| v > opts.zero_threshold)
        .ok_or_else(|| IdentError::ValveCurve {
            reason: format!(
                "v never exceeds {} (the valve never opened)",
                opts.zero_threshold
            ),
        })?;
    let i_sat = pts[i_min..]
        .iter()
        .position(|&(_, v)| v >= 1.0 - opts.full_threshold)
        .map(|i| i + i_min);
    let (u_sat, end) = match i_sat {
        Some(i) => (pts[i].0, i),
        None => (1.0, pts.len()),
    };
    let start = i_min + 1 + opts.edge_points;
    let stop = end.saturating_sub(opts.edge_points);
    let active = if start < stop {
        &pts[start..stop]
    } else {
        &[][..]
    };
    if active.len() < opts.min_fit_points {
        return Err(IdentError::ValveCurve {
            reason: format!(
                "{} points strictly between u_min = {} and u_sat = {u_sat} (after dropping {} \
                 at each edge), at least {} needed",
                active.len(),
                pts[i_min].0,
                opts.edge_points,
                opts.min_fit_points
            ),
        });
    }

    // Least squares v = α·u + β on centred data; kv = α, udz = −β/α.
    let n = active.len() as f64;
    let mu = active.iter().map(|p| p.0).sum::<f64>() / n;
    let mv = active.iter().map(|p| p.1).sum::<f64>() / n;
    let suu: f64 = active.iter().map(|p| (p.0 - mu).powi(2)).sum();
    let suv: f64 = active.iter().map(|p| (p.0 - mu) * (p.1 - mv)).sum();
    if suu <= 0.0 {
        return Err(IdentError::ValveCurve {
            reason: "the active range has a single duty".into(),
        });
    }
    let kv = suv / suu;
    if kv <= 0.0 {
        return Err(IdentError::ValveCurve {
            reason: format!("fitted slope kv = {kv} is not positive"),
        });
    }
    let udz = mu - mv / kv;
    let rms_residual = (active
        .iter()
        .map(|p| (p.1 - kv * (p.0 - udz)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Ok(ValveCurve {
        kv,
        udz,
        u_min: pts[i_min].0,
        u_sat,
        rms_residual,
        fit_points: active.len(),
    })
}

/// Means and bounds of kv, udz, u_min and u_sat over the conditions.
pub fn combine_conditions(curves: &[ValveCurve]) -> Result<ValveCompensation, IdentError> {
    if curves.is_empty() {
        return Err(IdentError::NoConditions);
    }
    Ok(ValveCompensation {
        kv: Spread::of(curves.iter().map(|c| c.kv)),
        udz: Spread::of(curves.iter().map(|c| c.udz)),
        u_min: Spread::of(curves.iter().map(|c| c.u_min)),
        u_sat: Spread::of(curves.iter().map(|c| c.u_sat)),
        conditions: curves.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    const T: f64 = 1.0 / 60.0;

    /// The open fraction of one PWM period, simulated event by event: a pulse of width uT opens
    /// the valve t_open after it starts if it is still on then, and the valve closes t_close
    /// after the pulse ends unless the next pulse has started by then.
    fn delay_law(u: f64, t_open: f64, t_close: f64) -> f64 {
        let width = u * T;
        if width < t_open {
            return 0.0; // the armature never pulls in
        }
        if width + t_close >= T {
            return 1.0; // the next pulse starts before the valve closes
        }
        // Open from t_open to width + t_close within each period.
        (width + t_close - t_open) / T
    }

    fn grid() -> Vec<f64> {
        (0..=100).map(|i| f64::from(i) / 100.0).collect()
    }

    #[test]
    fn pure_delay_law_gives_spec_values() {
        let pts: Vec<(f64, f64)> = grid()
            .into_iter()
            .map(|u| (u, delay_law(u, 3e-3, 1.5e-3)))
            .collect();
        let c = fit_valve_curve(&pts).unwrap();
        assert!((c.kv - 1.0).abs() < 1e-9, "{c:?}");
        assert!((c.udz - 0.09).abs() < 1e-9, "{c:?}");
        assert!((c.u_min - 0.18).abs() <= 0.01 + 1e-12, "{c:?}");
        assert!((c.u_sat - 0.91).abs() <= 0.01 + 1e-12, "{c:?}");
        assert!(c.rms_residual < 1e-12);
        assert!((c.virtual_duty(0.5) - 0.41).abs() < 1e-9);
        assert_eq!(c.virtual_duty(0.1), 0.0);
        assert_eq!(c.virtual_duty(0.95), 1.0);
    }

    /// Shuffled input gives the same fit; a least-squares line over the whole clamped grid
    /// would not (the SPEC's 1.12 / 0.13), which this reproduces as a check of the premise.
    #[test]
    fn order_does_not_matter_and_naive_fit_is_biased() {
        let mut pts: Vec<(f64, f64)> = grid()
            .into_iter()
            .map(|u| (u, delay_law(u, 3e-3, 1.5e-3)))
            .collect();
        let sorted = fit_valve_curve(&pts).unwrap();
        pts.reverse();
        pts.swap(3, 70);
        assert_eq!(fit_valve_curve(&pts).unwrap(), sorted);
        // Whole-grid fit of v > 0 points: slope differs clearly from 1.
        let act: Vec<&(f64, f64)> = pts.iter().filter(|p| p.1 > 0.0).collect();
        let n = act.len() as f64;
        let mu = act.iter().map(|p| p.0).sum::<f64>() / n;
        let mv = act.iter().map(|p| p.1).sum::<f64>() / n;
        let kv = act.iter().map(|p| (p.0 - mu) * (p.1 - mv)).sum::<f64>()
            / act.iter().map(|p| (p.0 - mu).powi(2)).sum::<f64>();
        assert!(kv > 1.05, "{kv}");
    }

    /// Pressure-dependent delays and a gain below one, plus measurement noise on v: each
    /// condition is recovered, and the combination's bounds hold every condition.
    #[test]
    fn noisy_pressure_dependent_conditions() {
        // (t_open, t_close, gain) per condition.
        let conditions = [
            (2.5e-3, 1.5e-3, 1.0),
            (3.0e-3, 1.5e-3, 0.97),
            (3.5e-3, 2.0e-3, 0.94),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.004).unwrap();
        let mut curves = Vec::new();
        for &(t_open, t_close, gain) in &conditions {
            let pts: Vec<(f64, f64)> = grid()
                .into_iter()
                .map(|u| {
                    let v = delay_law(u, t_open, t_close);
                    let v = if v >= 1.0 { 1.0 } else { gain * v };
                    let v = if v > 0.0 {
                        v + noise.sample(&mut rng)
                    } else {
                        v
                    };
                    (u, v)
                })
                .collect();
            let c = fit_valve_curve(&pts).unwrap();
            let udz = (t_open - t_close) / T;
            assert!((c.kv - gain).abs() < 0.01, "{c:?}");
            assert!((c.udz - udz).abs() < 0.005, "{c:?} vs {udz}");
            assert!((c.u_min - t_open / T).abs() <= 0.01 + 1e-12, "{c:?}");
            assert!(
                (c.u_sat - (1.0 - t_close / T)).abs() <= 0.01 + 1e-12,
                "{c:?}"
            );
            assert!(c.rms_residual < 0.006 && c.rms_residual > 0.002, "{c:?}");
            curves.push(c);
        }
        let comp = combine_conditions(&curves).unwrap();
        assert_eq!(comp.conditions, 3);
        let mean_kv = curves.iter().map(|c| c.kv).sum::<f64>() / 3.0;
        assert!((comp.kv.mean - mean_kv).abs() < 1e-15);
        for c in &curves {
            assert!(comp.kv.min <= c.kv && c.kv <= comp.kv.max);
            assert!(comp.udz.min <= c.udz && c.udz <= comp.udz.max);
            assert!(comp.u_min.min <= c.u_min && c.u_min <= comp.u_min.max);
            assert!(comp.u_sat.min <= c.u_sat && c.u_sat <= comp.u_sat.max);
        }
        // The udz spread reflects the delays: (1.0 ms … 1.5 ms)/T = 0.06 … 0.09.
        assert!((comp.udz.min - 0.06).abs() < 0.005 && (comp.udz.max - 0.09).abs() < 0.005);
    }

    #[test]
    fn edge_points_drop_a_ballistic_zone() {
        // A partial-stroke zone: the first active points pass only part of the flow. (Whether
        // the grid point 0.18 itself opens depends on rounding of 0.18·T = t_open; dropping two
        // edge points removes the zone either way.)
        let pts: Vec<(f64, f64)> = grid()
            .into_iter()
            .map(|u| {
                let v = delay_law(u, 3e-3, 1.5e-3);
                let v = if (0.18..0.205).contains(&u) {
                    0.5 * v
                } else {
                    v
                };
                (u, v)
            })
            .collect();
        let plain = fit_valve_curve(&pts).unwrap();
        assert!(
            (plain.udz - 0.09).abs() > 1e-4,
            "ballistic point biases the plain fit"
        );
        let opts = ValveFitOptions {
            edge_points: 2,
            ..ValveFitOptions::default()
        };
        let trimmed = fit_valve_curve_with(&pts, &opts).unwrap();
        assert!((trimmed.udz - 0.09).abs() < 1e-9 && (trimmed.kv - 1.0).abs() < 1e-9);
    }

    #[test]
    fn bad_curves_are_errors() {
        let closed: Vec<(f64, f64)> = grid().into_iter().map(|u| (u, 0.0)).collect();
        assert!(matches!(
            fit_valve_curve(&closed),
            Err(IdentError::ValveCurve { .. })
        ));
        let step: Vec<(f64, f64)> = grid()
            .into_iter()
            .map(|u| (u, if u < 0.5 { 0.0 } else { 1.0 }))
            .collect();
        assert!(fit_valve_curve(&step).is_err());
        assert!(matches!(
            fit_valve_curve(&[(0.1, f64::NAN), (0.2, 0.5)]),
            Err(IdentError::NonFinite { signal: "v", .. })
        ));
        assert!(matches!(
            combine_conditions(&[]),
            Err(IdentError::NoConditions)
        ));
        assert!(virtual_duty_points(&[0.1], &[1.0, 2.0], 1.0).is_err());
        let pts = virtual_duty_points(&[0.5], &[1.5e-4], 3e-4).unwrap();
        assert!((pts[0].1 - 0.5).abs() < 1e-15);
    }
}

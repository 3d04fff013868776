//! The paper's six performance indexes (SPEC §8), accumulated in O(1) per sample.
//!
//! ```text
//! L2[e] = √(mean e²)     eM = max |e|     L2[u] = √(mean u²) per valve (reported in % duty)
//! C[u] = L2[Δu]/L2[u],   Δu(k) = u(k) − u(k−1)
//! L2[qess] = √(mean e² over quasi-steady samples),  qessM = max |e| over them
//! ```
//!
//! The paper writes "L2 norm" but means the RMS (its Table IV values are per-sample averages);
//! SPEC §8 repairs this. The accumulator keeps running sums only, so a closed loop can feed it at
//! 200 Hz without storing the run, and `finish` can be called at any time.
//!
//! **Skip window.** Samples with `time_s < skip_s` (default 1 s, the paper's "first second
//! excluded") are not counted. They still set the previous duty, so the first counted sample's
//! Δu is relative to the last excluded sample; when nothing was excluded (skip 0, or the run
//! starts after the window) the first counted sample's Δu is 0 — the run's first command is not
//! chattering.
//!
//! **Empty runs.** With no counted sample every index is 0 and `samples` is 0: check `samples`
//! before trusting the numbers. `l2_qess_deg`/`qess_max_deg` are `None` when no counted sample
//! was quasi-steady (sine and multi-sine trajectories).

use serde::{Deserialize, Serialize};

/// The paper excludes the first second of every run.
pub const DEFAULT_SKIP_S: f64 = 1.0;

/// One control sample as the indexes see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IndexSample {
    /// Time since the run started, s.
    pub time_s: f64,
    /// Tracking error e = θ − θd, deg (measured angle).
    pub error_deg: f64,
    /// Duty of the charging and the exhaust valve, each in 0..=1.
    pub duty: [f64; 2],
    /// θd is constant here and its transition has ended (T1/T2 only).
    pub quasi_steady: bool,
}

/// Running sums for the indexes of one run.
#[derive(Debug, Clone)]
pub struct IndexAccumulator {
    skip_s: f64,
    previous_duty: Option<[f64; 2]>,
    samples: usize,
    sum_e2: f64,
    max_abs_e: f64,
    sum_u2: [f64; 2],
    sum_du2: [f64; 2],
    qess_samples: usize,
    sum_qess2: f64,
    max_abs_qess: f64,
}

impl Default for IndexAccumulator {
    fn default() -> Self {
        Self::new(DEFAULT_SKIP_S)
    }
}

impl IndexAccumulator {
    /// Count samples from `skip_s` on.
    pub fn new(skip_s: f64) -> Self {
        Self {
            skip_s,
            previous_duty: None,
            samples: 0,
            sum_e2: 0.0,
            max_abs_e: 0.0,
            sum_u2: [0.0; 2],
            sum_du2: [0.0; 2],
            qess_samples: 0,
            sum_qess2: 0.0,
            max_abs_qess: 0.0,
        }
    }

    /// Add one sample (O(1), no allocation).
    #[inline]
    pub fn push(&mut self, sample: &IndexSample) {
        let previous = self.previous_duty.replace(sample.duty);
        if sample.time_s < self.skip_s {
            return;
        }
        let previous = previous.unwrap_or(sample.duty);
        self.samples += 1;
        let e = sample.error_deg;
        self.sum_e2 += e * e;
        if e.abs() > self.max_abs_e {
            self.max_abs_e = e.abs();
        }
        for i in 0..2 {
            let u = sample.duty[i];
            let du = u - previous[i];
            self.sum_u2[i] += u * u;
            self.sum_du2[i] += du * du;
        }
        if sample.quasi_steady {
            self.qess_samples += 1;
            self.sum_qess2 += e * e;
            if e.abs() > self.max_abs_qess {
                self.max_abs_qess = e.abs();
            }
        }
    }

    /// Samples counted so far.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The indexes of the samples counted so far.
    pub fn finish(&self) -> Indexes {
        let n = self.samples.max(1) as f64;
        let mut l2_u_pct = [0.0; 2];
        let mut c_u = [0.0; 2];
        for i in 0..2 {
            let l2_u = (self.sum_u2[i] / n).sqrt();
            let l2_du = (self.sum_du2[i] / n).sqrt();
            l2_u_pct[i] = 100.0 * l2_u;
            c_u[i] = if l2_u > 0.0 { l2_du / l2_u } else { 0.0 };
        }
        let (l2_qess_deg, qess_max_deg) = if self.qess_samples > 0 {
            (
                Some((self.sum_qess2 / self.qess_samples as f64).sqrt()),
                Some(self.max_abs_qess),
            )
        } else {
            (None, None)
        };
        Indexes {
            l2_e_deg: (self.sum_e2 / n).sqrt(),
            e_max_deg: self.max_abs_e,
            l2_u_pct,
            c_u,
            l2_qess_deg,
            qess_max_deg,
            samples: self.samples,
            qess_samples: self.qess_samples,
        }
    }
}

/// The paper's Table IV row for one run. Serialized with the keys the CLI prints:
/// `L2_e`, `eM`, `L2_u1`, `L2_u2`, `C_u1`, `C_u2`, `L2_qess`, `qessM` (null when `None`),
/// `samples`, `qess_samples`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(into = "IndexesJson", from = "IndexesJson")]
pub struct Indexes {
    /// `L2[e]` = RMS tracking error, deg.
    pub l2_e_deg: f64,
    /// eM = max |e|, deg.
    pub e_max_deg: f64,
    /// `L2[u]` of the charging and the exhaust valve, % duty.
    pub l2_u_pct: [f64; 2],
    /// `C[u]` = `L2[Δu]`/`L2[u]` per valve (dimensionless; 0 when `L2[u]` = 0).
    pub c_u: [f64; 2],
    /// `L2[qess]` = RMS error over quasi-steady samples, deg.
    pub l2_qess_deg: Option<f64>,
    /// qessM = max |e| over quasi-steady samples, deg.
    pub qess_max_deg: Option<f64>,
    /// Samples counted (after the skip window).
    pub samples: usize,
    /// Of those, quasi-steady samples.
    pub qess_samples: usize,
}

/// The flat JSON form of [`Indexes`].
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct IndexesJson {
    #[serde(rename = "L2_e")]
    l2_e: f64,
    #[serde(rename = "eM")]
    e_m: f64,
    #[serde(rename = "L2_u1")]
    l2_u1: f64,
    #[serde(rename = "L2_u2")]
    l2_u2: f64,
    #[serde(rename = "C_u1")]
    c_u1: f64,
    #[serde(rename = "C_u2")]
    c_u2: f64,
    #[serde(rename = "L2_qess")]
    l2_qess: Option<f64>,
    #[serde(rename = "qessM")]
    qess_m: Option<f64>,
    samples: usize,
    qess_samples: usize,
}

impl From<Indexes> for IndexesJson {
    fn from(i: Indexes) -> Self {
        Self {
            l2_e: i.l2_e_deg,
            e_m: i.e_max_deg,
            l2_u1: i.l2_u_pct[0],
            l2_u2: i.l2_u_pct[1],
            c_u1: i.c_u[0],
            c_u2: i.c_u[1],
            l2_qess: i.l2_qess_deg,
            qess_m: i.qess_max_deg,
            samples: i.samples,
            qess_samples: i.qess_samples,
        }
    }
}

impl From<IndexesJson> for Indexes {
    fn from(j: IndexesJson) -> Self {
        Self {
            l2_e_deg: j.l2_e,
            e_max_deg: j.e_m,
            l2_u_pct: [j.l2_u1, j.l2_u2],
            c_u: [j.c_u1, j.c_u2],
            l2_qess_deg: j.l2_qess,
            qess_max_deg: j.qess_m,
            samples: j.samples,
            qess_samples: j.qess_samples,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(time_s: f64, error_deg: f64, duty: [f64; 2], quasi_steady: bool) -> IndexSample {
        IndexSample {
            time_s,
            error_deg,
            duty,
            quasi_steady,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn hand_computed_short_sequence() {
        // skip 0: every sample counts; the first Δu is 0.
        let mut acc = IndexAccumulator::new(0.0);
        acc.push(&sample(0.0, 1.0, [0.5, 0.0], false));
        acc.push(&sample(0.1, -2.0, [0.3, 0.0], true));
        acc.push(&sample(0.2, 2.0, [0.0, 0.4], true));
        let i = acc.finish();
        assert_eq!(i.samples, 3);
        // L2[e] = √((1 + 4 + 4)/3) = √3
        assert!(close(i.l2_e_deg, 3.0_f64.sqrt()), "{}", i.l2_e_deg);
        assert!(close(i.e_max_deg, 2.0));
        // u1: 0.5, 0.3, 0 → √(0.34/3); Δu1: 0, −0.2, −0.3 → √(0.13/3)
        let l2_u1 = (0.34_f64 / 3.0).sqrt();
        assert!(close(i.l2_u_pct[0], 100.0 * l2_u1));
        assert!(close(i.c_u[0], (0.13_f64 / 3.0).sqrt() / l2_u1));
        // u2: 0, 0, 0.4 → √(0.16/3); Δu2: 0, 0, 0.4 → C = 1
        assert!(close(i.l2_u_pct[1], 100.0 * (0.16_f64 / 3.0).sqrt()));
        assert!(close(i.c_u[1], 1.0));
        // qess over the last two: √((4 + 4)/2) = 2, max 2
        assert!(close(i.l2_qess_deg.unwrap(), 2.0));
        assert!(close(i.qess_max_deg.unwrap(), 2.0));
        assert_eq!(i.qess_samples, 2);
    }

    #[test]
    fn skip_window_excludes_early_samples_but_keeps_their_duty_for_delta_u() {
        let mut acc = IndexAccumulator::new(1.0);
        // Large errors inside the window must not count.
        acc.push(&sample(0.0, 50.0, [0.0, 0.0], true));
        acc.push(&sample(0.995, -40.0, [0.2, 0.0], true));
        assert_eq!(acc.samples(), 0);
        acc.push(&sample(1.0, 0.5, [0.6, 0.0], false));
        acc.push(&sample(1.005, -0.5, [0.6, 0.0], false));
        let i = acc.finish();
        assert_eq!(i.samples, 2);
        assert!(close(i.l2_e_deg, 0.5));
        assert!(close(i.e_max_deg, 0.5));
        // Δu1 = 0.6 − 0.2 (relative to the last excluded sample), then 0.
        let l2_du = (0.16_f64 / 2.0).sqrt();
        assert!(close(i.l2_u_pct[0], 60.0));
        assert!(close(i.c_u[0], l2_du / 0.6));
        // No quasi-steady sample was counted.
        assert_eq!(i.l2_qess_deg, None);
        assert_eq!(i.qess_max_deg, None);
        // Zero duty gives C[u] = 0, not NaN.
        assert_eq!(i.l2_u_pct[1], 0.0);
        assert_eq!(i.c_u[1], 0.0);
    }

    #[test]
    fn sine_run_has_no_qess_and_constant_duty_has_no_chattering() {
        let mut acc = IndexAccumulator::default();
        for k in 0..2000 {
            let t = k as f64 * 0.005;
            let e = 0.3 * (std::f64::consts::TAU * 0.5 * t).sin();
            acc.push(&sample(t, e, [0.25, 0.1], false));
        }
        let i = acc.finish();
        assert_eq!(i.samples, 1800);
        assert!(i.l2_qess_deg.is_none() && i.qess_max_deg.is_none());
        // 9 s of a 0.5 Hz sine: whole periods of sin², RMS = amplitude/√2.
        assert!(
            (i.l2_e_deg - 0.3 / 2.0_f64.sqrt()).abs() < 1e-9,
            "{}",
            i.l2_e_deg
        );
        assert!((i.e_max_deg - 0.3).abs() < 1e-6);
        assert!(close(i.l2_u_pct[0], 25.0) && close(i.l2_u_pct[1], 10.0));
        assert_eq!(i.c_u, [0.0, 0.0]);
    }

    #[test]
    fn empty_run_reports_zero_samples() {
        let i = IndexAccumulator::new(1.0).finish();
        assert_eq!(i.samples, 0);
        assert_eq!(i.l2_e_deg, 0.0);
        assert_eq!(i.l2_qess_deg, None);
    }

    #[test]
    fn json_uses_the_cli_keys_and_round_trips() {
        let i = Indexes {
            l2_e_deg: 0.21,
            e_max_deg: 1.03,
            l2_u_pct: [30.0, 12.5],
            c_u: [0.1, 0.2],
            l2_qess_deg: None,
            qess_max_deg: Some(0.4),
            samples: 2800,
            qess_samples: 7,
        };
        let json = serde_json::to_value(i).unwrap();
        assert_eq!(json["L2_e"], 0.21);
        assert_eq!(json["eM"], 1.03);
        assert_eq!(json["L2_u1"], 30.0);
        assert_eq!(json["L2_u2"], 12.5);
        assert_eq!(json["C_u1"], 0.1);
        assert_eq!(json["C_u2"], 0.2);
        assert!(json["L2_qess"].is_null());
        assert_eq!(json["qessM"], 0.4);
        assert_eq!(json["samples"], 2800);
        let back: Indexes = serde_json::from_value(json).unwrap();
        assert_eq!(back, i);
    }
}

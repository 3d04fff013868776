//! Multi-sine excitation with a minimized relative peak factor (SPEC §4, Eqs. 1–3).
//!
//! ```text
//! x(t) = Σ_{k} Ak sin(2π fk t + φk) + B,    fk = k·f0 for the consecutive lines k·f0 in (lo, hi]
//! Ak = A/√N (flat power spectrum)           RPF = (max − min)/(2√2·rms) of the AC part
//! ```
//!
//! Why this shape: the actuator pressure cannot move arbitrarily fast and must stay positive, so
//! the identification input needs power spread evenly over the band of interest while its range
//! stays small. A low RPF packs the most power into a given range, which is what the phases are
//! for: with all phases zero the RPF is 3.32 (N = 20), Schroeder's phases bring it to 1.30, and
//! iterative clipping (below) to ≈ 1.08.
//!
//! **Phase search** (SPEC §4, ours): start from Schroeder's phases φi = −πi(i−1)/N; then,
//! `iterations` times, synthesize one period at `sample_hz`, clip it at `clip_alpha`·max|x|, take
//! the DFT of the clipped period at the excited lines (direct sums over precomputed sine/cosine
//! tables), keep its phases and restore the flat amplitudes. The best RPF seen is kept.
//! `restarts` more searches start from uniformly random phases drawn from a ChaCha8 stream
//! seeded by `seed`, so the seed of the search is config and the result is reproducible.
//!
//! **Scaling**: the unit design is scaled so that the continuous signal spans exactly
//! `[min, max]` over one period. The extremes are located on the synthesized period and then
//! refined in continuous time by Newton steps on the analytic derivative, so every sample also
//! lies inside `[min, max]`.
//!
//! **Evaluation** is analytic and allocation-free: the lines are consecutive harmonics, so one
//! `sin_cos` for the base angle and one for the first line feed a rotation recurrence for all
//! others (a few multiply-adds per line); `derivatives` returns the value and its first three
//! time derivatives, which the trajectory T4 needs.

use std::f64::consts::{PI, TAU};

use frsba_config::{Invalid, Validate, finite, positive};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SignalError;

/// Largest period length accepted, in samples (memory and design time stay bounded).
const MAX_PERIOD_SAMPLES: usize = 20_000_000;

pub(crate) fn default_f0_hz() -> f64 {
    0.05
}
pub(crate) fn default_sample_hz() -> f64 {
    200.0
}
pub(crate) fn default_clip_alpha() -> f64 {
    0.9
}
pub(crate) fn default_iterations() -> usize {
    300
}
pub(crate) fn default_restarts() -> usize {
    4
}

/// What to design. `min`/`max` carry the unit of the signal (kPa for the identification
/// pressure, deg for trajectory T4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultisineSpec {
    /// Frequency resolution, Hz; the period is 1/f0 (0.05 Hz → 20 s).
    #[serde(default = "default_f0_hz")]
    pub f0_hz: f64,
    /// Band `[lo, hi]`, Hz: the lines are k·f0 with lo < k·f0 ≤ hi (N = 20 for [0, 1] Hz).
    pub band_hz: [f64; 2],
    /// Lowest value of the signal over one period.
    pub min: f64,
    /// Highest value of the signal over one period.
    pub max: f64,
    /// Rate at which one period is synthesized during the design, Hz; 1/f0 · sample_hz must be an
    /// integer.
    #[serde(default = "default_sample_hz")]
    pub sample_hz: f64,
    /// Clipping level of the phase search, as a fraction of the peak, in (0, 1].
    #[serde(default = "default_clip_alpha")]
    pub clip_alpha: f64,
    /// Clipping iterations per start.
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    /// Extra starts from random phases (after the Schroeder start).
    #[serde(default = "default_restarts")]
    pub restarts: usize,
    /// Seed of the random restarts (ChaCha8).
    pub seed: u64,
}

/// The excited lines and the period grid that follow from a spec.
#[derive(Debug, Clone, Copy)]
struct Lines {
    /// Harmonic index of the first line (fk = k·f0).
    k_first: usize,
    /// Number of lines N.
    count: usize,
    /// Samples in one period.
    period_samples: usize,
}

impl MultisineSpec {
    fn lines(&self) -> Result<Lines, Invalid> {
        positive("f0_hz", self.f0_hz)?;
        positive("sample_hz", self.sample_hz)?;
        let [lo, hi] = self.band_hz;
        let band_text = format!("[{lo}, {hi}]");
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo < hi) {
            return Err(Invalid::new(
                "band_hz",
                band_text,
                "must be finite with 0 <= lo < hi",
            ));
        }
        // A small tolerance so that 1.0/0.05 counts as the 20th line despite rounding.
        let k_first = (lo / self.f0_hz + 1e-9).floor() + 1.0;
        let k_last = (hi / self.f0_hz + 1e-9).floor();
        if k_last < k_first {
            return Err(Invalid::new(
                "band_hz",
                band_text,
                format!("contains no line k·f0_hz (f0_hz = {})", self.f0_hz),
            ));
        }
        let exact = self.sample_hz / self.f0_hz;
        let period_samples = exact.round();
        if (exact - period_samples).abs() > 1e-9 * exact.max(1.0) {
            return Err(Invalid::new(
                "sample_hz",
                self.sample_hz,
                format!("one period (1/f0_hz) must hold an integer number of samples, not {exact}"),
            ));
        }
        if period_samples > MAX_PERIOD_SAMPLES as f64 {
            return Err(Invalid::new(
                "sample_hz",
                self.sample_hz,
                format!(
                    "one period would hold {period_samples} samples (at most {MAX_PERIOD_SAMPLES})"
                ),
            ));
        }
        if 2.0 * k_last >= period_samples {
            return Err(Invalid::new(
                "band_hz",
                band_text,
                format!(
                    "the highest line must lie below the Nyquist frequency sample_hz/2 = {}",
                    self.sample_hz / 2.0
                ),
            ));
        }
        Ok(Lines {
            k_first: k_first as usize,
            count: (k_last - k_first) as usize + 1,
            period_samples: period_samples as usize,
        })
    }
}

impl Validate for MultisineSpec {
    fn validate(&self) -> Result<(), Invalid> {
        self.lines()?;
        finite("min", self.min)?;
        finite("max", self.max)?;
        if self.max <= self.min {
            return Err(Invalid::new(
                "max",
                self.max,
                format!("must be greater than min ({})", self.min),
            ));
        }
        if !(self.clip_alpha > 0.0 && self.clip_alpha <= 1.0) {
            return Err(Invalid::new(
                "clip_alpha",
                self.clip_alpha,
                "must lie in (0, 1]",
            ));
        }
        Ok(())
    }
}

/// A designed multi-sine: Σ Ak sin(2π fk t + φk) + B, analytic in t.
#[derive(Debug, Clone)]
pub struct Multisine {
    f0_hz: f64,
    period_s: f64,
    sample_hz: f64,
    period_samples: usize,
    k_first: usize,
    min: f64,
    max: f64,
    frequencies_hz: Vec<f64>,
    omegas_rad_s: Vec<f64>,
    amplitudes: Vec<f64>,
    phases_rad: Vec<f64>,
    /// Ak·cos φk and Ak·sin φk: Ak sin(θ + φk) = a_cos·sin θ + a_sin·cos θ.
    a_cos: Vec<f64>,
    a_sin: Vec<f64>,
    offset: f64,
    rpf_zero_phase: f64,
    rpf_schroeder: f64,
    rpf: f64,
    time_of_min_s: f64,
    time_of_max_s: f64,
}

impl Multisine {
    /// Design the phases and scale the signal to `[spec.min, spec.max]`.
    pub fn design(spec: &MultisineSpec) -> Result<Self, SignalError> {
        spec.validate()?;
        let lines = spec.lines()?;
        let n = lines.count;
        let grid = Grid::new(lines);
        let mut x = vec![0.0; lines.period_samples];

        let rpf_zero_phase = grid.rpf(&vec![0.0; n], &mut x);
        let schroeder: Vec<f64> = (1..=n)
            .map(|i| wrap_phase(-PI * (i * (i - 1)) as f64 / n as f64))
            .collect();
        let rpf_schroeder = grid.rpf(&schroeder, &mut x);

        let (mut best_phases, mut best_rpf) =
            grid.clip_search(&schroeder, spec.clip_alpha, spec.iterations, &mut x);
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let mut start = vec![0.0; n];
        for _ in 0..spec.restarts {
            for phase in &mut start {
                *phase = rng.random_range(-PI..PI);
            }
            let (phases, rpf) = grid.clip_search(&start, spec.clip_alpha, spec.iterations, &mut x);
            if rpf < best_rpf {
                best_rpf = rpf;
                best_phases = phases;
            }
        }

        // The unit design (Ak = 1/√N, B = 0), then its continuous extremes.
        let unit = 1.0 / (n as f64).sqrt();
        let frequencies_hz: Vec<f64> = (0..n)
            .map(|i| (lines.k_first + i) as f64 * spec.f0_hz)
            .collect();
        let omegas_rad_s: Vec<f64> = frequencies_hz.iter().map(|f| TAU * f).collect();
        let mut signal = Self {
            f0_hz: spec.f0_hz,
            period_s: 1.0 / spec.f0_hz,
            sample_hz: spec.sample_hz,
            period_samples: lines.period_samples,
            k_first: lines.k_first,
            min: spec.min,
            max: spec.max,
            frequencies_hz,
            omegas_rad_s,
            amplitudes: vec![unit; n],
            a_cos: best_phases.iter().map(|p| unit * p.cos()).collect(),
            a_sin: best_phases.iter().map(|p| unit * p.sin()).collect(),
            phases_rad: best_phases,
            offset: 0.0,
            rpf_zero_phase,
            rpf_schroeder,
            rpf: best_rpf,
            time_of_min_s: 0.0,
            time_of_max_s: 0.0,
        };
        grid.synthesize(&signal.phases_rad, &mut x);
        let (mut i_min, mut i_max) = (0, 0);
        for (i, v) in x.iter().enumerate() {
            if *v < x[i_min] {
                i_min = i;
            }
            if *v > x[i_max] {
                i_max = i;
            }
        }
        let (t_min, x_min) = signal.refine_extremum(i_min, x[i_min], -1.0);
        let (t_max, x_max) = signal.refine_extremum(i_max, x[i_max], 1.0);

        let scale = (spec.max - spec.min) / (x_max - x_min);
        for v in signal
            .amplitudes
            .iter_mut()
            .chain(signal.a_cos.iter_mut())
            .chain(signal.a_sin.iter_mut())
        {
            *v *= scale;
        }
        signal.offset = spec.min - scale * x_min;
        signal.time_of_min_s = t_min;
        signal.time_of_max_s = t_max;
        Ok(signal)
    }

    /// Newton steps on d/dt from the sample `index` toward the continuous extremum (`sign` +1 for
    /// a maximum, −1 for a minimum). Stays within one sample of the start; returns the time and
    /// the better of the sampled and the refined value.
    fn refine_extremum(&self, index: usize, sampled: f64, sign: f64) -> (f64, f64) {
        let dt_s = 1.0 / self.sample_hz;
        let t0 = index as f64 * dt_s;
        let mut t = t0;
        for _ in 0..30 {
            let [_, d1, d2, _] = self.derivatives(t);
            // A maximum needs d2 < 0, a minimum d2 > 0.
            if sign * d2 >= 0.0 {
                break;
            }
            let step = -d1 / d2;
            let next = t + step;
            if (next - t0).abs() > dt_s {
                break;
            }
            t = next;
            if step.abs() < 1e-13 * self.period_s {
                break;
            }
        }
        let refined = self.value(t);
        if sign * refined > sign * sampled {
            (t.rem_euclid(self.period_s), refined)
        } else {
            (t0, sampled)
        }
    }

    /// The signal at `t_s`.
    #[inline]
    pub fn value(&self, t_s: f64) -> f64 {
        let (s1, c1, mut sk, mut ck) = self.base_angles(t_s);
        let mut v = self.offset;
        for i in 0..self.a_cos.len() {
            v += self.a_cos[i] * sk + self.a_sin[i] * ck;
            (sk, ck) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
        }
        v
    }

    /// `[x, ẋ, ẍ, x⁽³⁾]` at `t_s` (per second, per second², per second³), analytic.
    #[inline]
    pub fn derivatives(&self, t_s: f64) -> [f64; 4] {
        let (s1, c1, mut sk, mut ck) = self.base_angles(t_s);
        let mut out = [self.offset, 0.0, 0.0, 0.0];
        for i in 0..self.a_cos.len() {
            // a·sin(kθ + φ) and a·cos(kθ + φ)
            let sin_term = self.a_cos[i] * sk + self.a_sin[i] * ck;
            let cos_term = self.a_cos[i] * ck - self.a_sin[i] * sk;
            let w = self.omegas_rad_s[i];
            let w2 = w * w;
            out[0] += sin_term;
            out[1] += w * cos_term;
            out[2] -= w2 * sin_term;
            out[3] -= w2 * w * cos_term;
            (sk, ck) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
        }
        out
    }

    /// sin/cos of the base angle 2πf0·t and of the first line's angle k_first·2πf0·t, with t
    /// reduced to one period first so that accuracy does not degrade with time.
    #[inline]
    fn base_angles(&self, t_s: f64) -> (f64, f64, f64, f64) {
        let theta = TAU * self.f0_hz * t_s.rem_euclid(self.period_s);
        let (s1, c1) = theta.sin_cos();
        let (sk, ck) = if self.k_first == 1 {
            (s1, c1)
        } else {
            (self.k_first as f64 * theta).sin_cos()
        };
        (s1, c1, sk, ck)
    }

    /// One period sampled at the design rate: `value(i / sample_hz)` for i in 0..samples.
    pub fn period_samples(&self) -> Vec<f64> {
        (0..self.period_samples)
            .map(|i| self.value(i as f64 / self.sample_hz))
            .collect()
    }

    /// Line frequencies fk = k·f0, Hz, ascending.
    pub fn frequencies_hz(&self) -> &[f64] {
        &self.frequencies_hz
    }

    /// Line amplitudes Ak (all equal: A/√N), in the unit of `min`/`max`.
    pub fn amplitudes(&self) -> &[f64] {
        &self.amplitudes
    }

    /// Line phases φk, rad, in (−π, π].
    pub fn phases(&self) -> &[f64] {
        &self.phases_rad
    }

    /// The offset B.
    pub fn offset(&self) -> f64 {
        self.offset
    }

    /// Number of lines N.
    pub fn line_count(&self) -> usize {
        self.a_cos.len()
    }

    /// Period 1/f0, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Rate at which the period was synthesized during the design, Hz.
    pub fn sample_hz(&self) -> f64 {
        self.sample_hz
    }

    /// Samples in one period at `sample_hz`.
    pub fn samples_per_period(&self) -> usize {
        self.period_samples
    }

    /// The range the signal spans over one period: `[spec.min, spec.max]`.
    pub fn range(&self) -> [f64; 2] {
        [self.min, self.max]
    }

    /// Time within the first period at which the signal reaches `min`, s (the signal is at
    /// rest there: a smooth minimum).
    pub fn time_of_min_s(&self) -> f64 {
        self.time_of_min_s
    }

    /// Time within the first period at which the signal reaches `max`, s.
    pub fn time_of_max_s(&self) -> f64 {
        self.time_of_max_s
    }

    /// RPF of the flat multi-sine with all phases zero (the reference point, 3.32 for N = 20).
    pub fn rpf_zero_phase(&self) -> f64 {
        self.rpf_zero_phase
    }

    /// RPF with Schroeder's phases (≈ 1.30).
    pub fn rpf_schroeder(&self) -> f64 {
        self.rpf_schroeder
    }

    /// RPF of the designed signal, on the synthesized period.
    pub fn rpf(&self) -> f64 {
        self.rpf
    }
}

/// Wrap a phase to (−π, π].
fn wrap_phase(phase: f64) -> f64 {
    let wrapped = (phase + PI).rem_euclid(TAU) - PI;
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// RPF of a sampled signal: (max − min)/(2√2·rms) of its AC part.
pub fn rpf_of(samples: &[f64]) -> f64 {
    if samples.is_empty() {
        return 0.0;
    }
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let (mut lo, mut hi, mut sq) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
    for v in samples {
        let ac = v - mean;
        lo = lo.min(ac);
        hi = hi.max(ac);
        sq += ac * ac;
    }
    let rms = (sq / n).sqrt();
    if rms > 0.0 {
        (hi - lo) / (2.0 * std::f64::consts::SQRT_2 * rms)
    } else {
        0.0
    }
}

/// The design grid: one period at `period_samples` points and sin/cos tables of 2πj/M, so that
/// line k at sample n reads index (k·n) mod M.
struct Grid {
    lines: Lines,
    unit: f64,
    sin_table: Vec<f64>,
    cos_table: Vec<f64>,
}

impl Grid {
    fn new(lines: Lines) -> Self {
        let m = lines.period_samples;
        let (sin_table, cos_table) = (0..m)
            .map(|j| (TAU * j as f64 / m as f64).sin_cos())
            .unzip();
        Self {
            lines,
            unit: 1.0 / (lines.count as f64).sqrt(),
            sin_table,
            cos_table,
        }
    }

    /// x[n] = Σ (1/√N) sin(2π k n/M + φ).
    fn synthesize(&self, phases: &[f64], x: &mut [f64]) {
        let m = self.lines.period_samples;
        x.fill(0.0);
        for (i, phase) in phases.iter().enumerate() {
            let k = self.lines.k_first + i;
            let (sp, cp) = phase.sin_cos();
            let (ac, as_) = (self.unit * cp, self.unit * sp);
            let mut idx = 0;
            for v in x.iter_mut() {
                *v += ac * self.sin_table[idx] + as_ * self.cos_table[idx];
                idx += k;
                if idx >= m {
                    idx -= m;
                }
            }
        }
    }

    fn rpf(&self, phases: &[f64], x: &mut [f64]) -> f64 {
        self.synthesize(phases, x);
        rpf_of(x)
    }

    /// Phases of the DFT of `x` at the excited lines: for x = a·sin(θ + φ),
    /// Σ x sin θ = (M a/2) cos φ and Σ x cos θ = (M a/2) sin φ.
    fn line_phases(&self, x: &[f64], phases: &mut [f64]) {
        let m = self.lines.period_samples;
        for (i, phase) in phases.iter_mut().enumerate() {
            let k = self.lines.k_first + i;
            let (mut s, mut c) = (0.0, 0.0);
            let mut idx = 0;
            for v in x {
                s += v * self.sin_table[idx];
                c += v * self.cos_table[idx];
                idx += k;
                if idx >= m {
                    idx -= m;
                }
            }
            *phase = c.atan2(s);
        }
    }

    /// Iterative clipping from `start`; returns the best phases seen and their RPF.
    fn clip_search(
        &self,
        start: &[f64],
        alpha: f64,
        iterations: usize,
        x: &mut [f64],
    ) -> (Vec<f64>, f64) {
        let mut phases = start.iter().map(|p| wrap_phase(*p)).collect::<Vec<_>>();
        let mut best_rpf = self.rpf(&phases, x);
        let mut best = phases.clone();
        for _ in 0..iterations {
            // x holds the synthesis of `phases`; it has no DC line, so its mean is zero.
            let peak = x.iter().fold(0.0_f64, |p, v| p.max(v.abs()));
            let level = alpha * peak;
            for v in x.iter_mut() {
                *v = v.clamp(-level, level);
            }
            self.line_phases(x, &mut phases);
            let rpf = self.rpf(&phases, x);
            if rpf < best_rpf {
                best_rpf = rpf;
                best.copy_from_slice(&phases);
            }
        }
        (best, best_rpf)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::OnceLock;

    use super::*;

    fn spec(band_hi: f64, seed: u64) -> MultisineSpec {
        MultisineSpec {
            f0_hz: 0.05,
            band_hz: [0.0, band_hi],
            min: 20.0,
            max: 90.0,
            sample_hz: 200.0,
            clip_alpha: 0.9,
            iterations: 300,
            restarts: 4,
            seed,
        }
    }

    /// Independent reference: direct evaluation of Σ Ak sin(2π fk t + φk) + B with libm.
    fn direct(signal: &Multisine, t: f64) -> f64 {
        signal.offset()
            + signal
                .frequencies_hz()
                .iter()
                .zip(signal.amplitudes())
                .zip(signal.phases())
                .map(|((f, a), p)| a * (TAU * f * t + p).sin())
                .sum::<f64>()
    }

    #[test]
    fn line_count_follows_the_band() {
        let s20 = spec(1.0, 1);
        let s10 = spec(0.5, 1);
        assert_eq!(s20.lines().unwrap().count, 20);
        assert_eq!(s10.lines().unwrap().count, 10);
        assert_eq!(s20.lines().unwrap().k_first, 1);
        assert_eq!(s20.lines().unwrap().period_samples, 4000);
        let mut s = spec(1.0, 1);
        s.band_hz = [0.2, 0.5];
        let lines = s.lines().unwrap();
        assert_eq!((lines.k_first, lines.count), (5, 6));
    }

    #[test]
    fn rpf_of_one_sine_is_one_and_of_a_square_is_one_over_sqrt2() {
        let sine: Vec<f64> = (0..1000)
            .map(|i| 3.0 + 2.0 * (TAU * i as f64 / 1000.0).sin())
            .collect();
        assert!((rpf_of(&sine) - 1.0).abs() < 1e-4, "{}", rpf_of(&sine));
        let square: Vec<f64> = (0..1000)
            .map(|i| if i < 500 { 1.0 } else { -1.0 })
            .collect();
        assert!((rpf_of(&square) - 1.0 / 2.0_f64.sqrt()).abs() < 1e-12);
    }

    /// The default designs, shared by the tests (a design takes ~0.4 s in release, ~4 s in debug).
    fn n20() -> &'static Multisine {
        static DESIGN: OnceLock<Multisine> = OnceLock::new();
        DESIGN.get_or_init(|| Multisine::design(&spec(1.0, 7)).unwrap())
    }

    fn n10() -> &'static Multisine {
        static DESIGN: OnceLock<Multisine> = OnceLock::new();
        DESIGN.get_or_init(|| Multisine::design(&spec(0.5, 7)).unwrap())
    }

    #[test]
    fn n20_rpf_matches_the_spec() {
        let m = n20();
        assert_eq!(m.line_count(), 20);
        assert!(
            (m.rpf_zero_phase() - 3.32).abs() < 0.005,
            "{}",
            m.rpf_zero_phase()
        );
        assert!(
            (m.rpf_schroeder() - 1.30).abs() < 0.005,
            "{}",
            m.rpf_schroeder()
        );
        assert!(m.rpf() <= 1.10, "{}", m.rpf());
        // The reported RPF is that of the signal actually produced.
        let measured = rpf_of(&m.period_samples());
        assert!(
            (measured - m.rpf()).abs() < 1e-9,
            "{measured} vs {}",
            m.rpf()
        );
    }

    #[test]
    fn n10_rpf_matches_the_spec() {
        let m = n10();
        assert_eq!(m.line_count(), 10);
        assert!(
            (m.rpf_zero_phase() - 2.402).abs() < 0.005,
            "{}",
            m.rpf_zero_phase()
        );
        assert!(
            (m.rpf_schroeder() - 1.285).abs() < 0.005,
            "{}",
            m.rpf_schroeder()
        );
        assert!(m.rpf() <= 1.08, "{}", m.rpf());
        let measured = rpf_of(&m.period_samples());
        assert!(
            (measured - m.rpf()).abs() < 1e-9,
            "{measured} vs {}",
            m.rpf()
        );
    }

    #[test]
    fn schroeder_started_clipping_alone_reproduces_the_reference_study() {
        // SPEC §4 quotes 1.087 (N = 20) and 1.066 (N = 10) after clipping from Schroeder's
        // phases; without random restarts the search is exactly that.
        for (band_hi, expected) in [(1.0, 1.087), (0.5, 1.066)] {
            let mut s = spec(band_hi, 0);
            s.restarts = 0;
            let m = Multisine::design(&s).unwrap();
            assert!(
                (m.rpf() - expected).abs() < 0.002,
                "N = {}: {}",
                m.line_count(),
                m.rpf()
            );
            assert!(m.rpf() >= n20().rpf().min(n10().rpf()) - 1e-12);
        }
    }

    #[test]
    fn spans_exactly_min_to_max() {
        let m = n20();
        let samples = m.period_samples();
        let lo = samples.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = samples.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(lo >= 20.0 - 1e-9 && hi <= 90.0 + 1e-9, "[{lo}, {hi}]");
        // Sampled extremes are within the sampling error of the continuous ones.
        assert!(lo - 20.0 < 0.01 && 90.0 - hi < 0.01, "[{lo}, {hi}]");
        // The refined continuous extremes hit the bounds exactly, at rest.
        assert!((m.value(m.time_of_min_s()) - 20.0).abs() < 1e-9);
        assert!((m.value(m.time_of_max_s()) - 90.0).abs() < 1e-9);
        assert!(m.derivatives(m.time_of_min_s())[1].abs() < 1e-6);
        assert!(m.derivatives(m.time_of_max_s())[1].abs() < 1e-6);
        // A dense scan finds nothing beyond them.
        let dense_lo = (0..400_000)
            .map(|i| m.value(i as f64 * 5e-5))
            .fold(f64::INFINITY, f64::min);
        assert!(dense_lo >= 20.0 - 1e-9, "{dense_lo}");
        // Flat amplitudes Ak = A/√N.
        let a0 = m.amplitudes()[0];
        assert!(m.amplitudes().iter().all(|a| (a - a0).abs() < 1e-12));
    }

    #[test]
    fn value_matches_direct_evaluation_and_is_periodic() {
        let m = n10();
        for i in 0..500 {
            let t = i as f64 * 0.0731;
            assert!((m.value(t) - direct(m, t)).abs() < 1e-10, "t = {t}");
            assert!((m.value(t + 3.0 * m.period_s()) - m.value(t)).abs() < 1e-9);
        }
        let mut s = spec(0.5, 11);
        s.band_hz = [0.2, 0.5];
        s.restarts = 0;
        s.iterations = 20;
        let m = Multisine::design(&s).unwrap();
        assert_eq!(m.frequencies_hz()[0], 0.25);
        for i in 0..200 {
            let t = i as f64 * 0.0917;
            assert!((m.value(t) - direct(&m, t)).abs() < 1e-10, "t = {t}");
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let m = n20();
        let h = 1e-4;
        for i in 0..200 {
            let t = 0.013 + i as f64 * 0.1;
            let d = m.derivatives(t);
            assert!((d[0] - m.value(t)).abs() < 1e-12);
            let (dp, dm) = (m.derivatives(t + h), m.derivatives(t - h));
            for order in 1..4 {
                let fd = (dp[order - 1] - dm[order - 1]) / (2.0 * h);
                let scale = 1.0 + d[order].abs();
                assert!(
                    (fd - d[order]).abs() < 1e-5 * scale * (TAU).powi(order as i32),
                    "order {order} at t = {t}: {fd} vs {}",
                    d[order]
                );
            }
        }
    }

    #[test]
    fn same_seed_same_design_and_the_seed_matters() {
        let quick = |seed| {
            let mut s = spec(0.5, seed);
            s.iterations = 40;
            s.restarts = 3;
            Multisine::design(&s).unwrap()
        };
        let (a, b, c) = (quick(42), quick(42), quick(43));
        assert_eq!(a.phases(), b.phases());
        assert_eq!(a.offset().to_bits(), b.offset().to_bits());
        assert_eq!(a.rpf().to_bits(), b.rpf().to_bits());
        // The seed drives the restarts: another seed gives other random starts.
        assert_ne!(a.phases(), c.phases());
    }

    #[test]
    fn validation_names_the_field() {
        let mut s = spec(1.0, 1);
        s.sample_hz = 199.99;
        assert_eq!(s.validate().unwrap_err().field, "sample_hz");
        let mut s = spec(1.0, 1);
        s.band_hz = [0.0, 0.01];
        assert_eq!(s.validate().unwrap_err().field, "band_hz");
        let mut s = spec(1.0, 1);
        s.band_hz = [0.0, 150.0];
        let err = s.validate().unwrap_err();
        assert!(err.reason.contains("Nyquist"), "{err}");
        let mut s = spec(1.0, 1);
        s.max = 10.0;
        let err = s.validate().unwrap_err();
        assert_eq!((err.field.as_str(), err.value.as_str()), ("max", "10"));
        let mut s = spec(1.0, 1);
        s.clip_alpha = 1.5;
        assert_eq!(s.validate().unwrap_err().field, "clip_alpha");
        assert!(matches!(
            Multisine::design(&s),
            Err(SignalError::Invalid(Invalid { .. }))
        ));
    }

    #[test]
    fn spec_parses_with_defaults_and_rejects_unknown_fields() {
        let s: MultisineSpec =
            toml::from_str("band_hz = [0.0, 1.0]\nmin = 20.0\nmax = 90.0\nseed = 3\n").unwrap();
        assert_eq!(s.f0_hz, 0.05);
        assert_eq!(s.sample_hz, 200.0);
        assert_eq!(s.clip_alpha, 0.9);
        assert_eq!(s.iterations, 300);
        let err = toml::from_str::<MultisineSpec>(
            "band_hz = [0.0, 1.0]\nmin = 20.0\nmax = 90.0\nseed = 3\nmix = 1.0\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("mix"), "{err}");
    }

    #[test]
    fn wrap_phase_stays_in_half_open_interval() {
        for p in [-7.0 * PI, -PI, 0.0, PI, 3.0 * PI, 1e3] {
            let w = wrap_phase(p);
            assert!(w > -PI && w <= PI, "{p} -> {w}");
            assert!(((w - p) / TAU - ((w - p) / TAU).round()).abs() < 1e-9);
        }
    }
}

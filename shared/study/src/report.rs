//! What the study and the runs print and write: the paper's tables as text, the JSON shapes
//! scripts depend on, CSVs of every run, and the figures.

use std::fmt::Write as _;
use std::path::Path;

use frsba_ident::{Identified, Interval};
use frsba_signal::Indexes;
use serde::Serialize;

use crate::StudyError;
use crate::claims::ControllerKind;
use crate::closed_loop::{LogRow, TrackingRun};
use crate::config::ConfigSet;
use crate::study::StudyResult;

/// `{"value", "ci_low", "ci_high"}` of one parameter (99.7 % interval).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ParamJson {
    pub value: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

impl From<&Interval> for ParamJson {
    fn from(i: &Interval) -> Self {
        Self {
            value: i.value,
            ci_low: i.ci_low,
            ci_high: i.ci_high,
        }
    }
}

/// `frsba identify --json`.
#[derive(Debug, Clone, Serialize)]
pub struct IdentifyJson {
    pub a0: ParamJson,
    pub a1: ParamJson,
    pub b0: ParamJson,
    pub offset_deg: ParamJson,
    pub fit_pct: f64,
    pub samples_used: usize,
    pub sample_time_s: f64,
}

impl IdentifyJson {
    pub fn new(id: &Identified, sample_time_s: f64) -> Self {
        Self {
            a0: (&id.a0).into(),
            a1: (&id.a1).into(),
            b0: (&id.b0).into(),
            offset_deg: (&id.offset).into(),
            fit_pct: id.fit_pct,
            samples_used: id.samples_used,
            sample_time_s,
        }
    }
}

/// `frsba run --json`, and one row of the study's `table_iv`.
#[derive(Debug, Clone, Serialize)]
pub struct RunJson {
    pub controller: ControllerKind,
    pub trajectory: String,
    pub simulated_s: f64,
    pub indexes: Indexes,
}

impl RunJson {
    pub fn new(kind: ControllerKind, run: &TrackingRun) -> Self {
        Self {
            controller: kind,
            trajectory: run.trajectory.clone(),
            simulated_s: run.simulated_s,
            indexes: run.indexes,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct StudyIdentificationJson {
    /// Seed `first_seed`'s estimate with its 99.7 % intervals.
    pub a0: ParamJson,
    pub a1: ParamJson,
    pub b0: ParamJson,
    pub offset_deg: ParamJson,
    /// Means over the seeds.
    pub fit_data1_validation_pct: f64,
    pub fit_data2_pct: f64,
    /// The lowest over the seeds.
    pub fit_data1_validation_pct_min: f64,
    pub fit_data2_pct_min: f64,
    pub kv: f64,
    pub udz: f64,
    pub u_min: f64,
    pub u_sat: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ClaimJson {
    pub claim: String,
    pub holds: bool,
    pub share_of_runs: f64,
    pub required: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct RelayJson {
    pub ku_pct_per_deg: f64,
    pub tu_s: f64,
    pub amplitude_deg: f64,
    pub cycles: u32,
    pub ziegler_nichols: frsba_control::PidGains,
    pub steps: frsba_control::PidGains,
    pub tracking: frsba_control::PidGains,
}

/// `frsba study --json`.
#[derive(Debug, Clone, Serialize)]
pub struct StudyJson {
    /// Seeds that succeeded: the tables and claims are over these.
    pub seeds: usize,
    /// Seeds that failed (identification or a run), with the stage and the error.
    pub seeds_failed: usize,
    pub failures: Vec<crate::study::SeedFailure>,
    /// The static map and what each trajectory needs; unreachable ones were not run.
    pub reach: crate::reach::ReachReport,
    /// Data 1's and Data 2's pressure range and where it came from (`source`: measured from
    /// the static map, or fixed by study.toml).
    pub excitation_placement: crate::placement::Placement,
    pub identification: StudyIdentificationJson,
    pub relay: RelayJson,
    /// One run object per controller × trajectory; indexes are the means over the seeds.
    pub table_iv: Vec<RunJson>,
    /// The standard deviations over the seeds, same order as `table_iv`.
    pub table_iv_std: Vec<RunJson>,
    pub claims: Vec<ClaimJson>,
    pub wall_s: f64,
}

fn mean(x: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = x.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    s / n.max(1) as f64
}

fn min(x: impl Iterator<Item = f64>) -> f64 {
    x.fold(f64::INFINITY, f64::min)
}

impl StudyJson {
    pub fn new(r: &StudyResult) -> Result<Self, StudyError> {
        let first = r.seeds.first().ok_or(StudyError::NoSeed)?;
        let id = &first.identification.estimate;
        let comp = &r.bench.compensation;
        let fits1 = || {
            r.seeds
                .iter()
                .map(|s| s.identification.fit_data1_validation_pct)
        };
        let fits2 = || r.seeds.iter().map(|s| s.identification.fit_data2_pct);
        let row = |row: &crate::study::TableRow, idx: Indexes| RunJson {
            controller: row.controller,
            trajectory: row.trajectory.clone(),
            simulated_s: row.simulated_s,
            indexes: idx,
        };
        let t = &r.tuning;
        Ok(Self {
            seeds: r.seeds.len(),
            seeds_failed: r.failures.len(),
            failures: r.failures.clone(),
            reach: r.reach.clone(),
            excitation_placement: r.placement.clone(),
            identification: StudyIdentificationJson {
                a0: (&id.a0).into(),
                a1: (&id.a1).into(),
                b0: (&id.b0).into(),
                offset_deg: (&id.offset).into(),
                fit_data1_validation_pct: mean(fits1()),
                fit_data2_pct: mean(fits2()),
                fit_data1_validation_pct_min: min(fits1()),
                fit_data2_pct_min: min(fits2()),
                kv: comp.kv.mean,
                udz: comp.udz.mean,
                u_min: comp.u_min.mean,
                u_sat: comp.u_sat.mean,
            },
            relay: RelayJson {
                ku_pct_per_deg: t.result.ku,
                tu_s: t.result.tu_s,
                amplitude_deg: t.result.amplitude_deg,
                cycles: t.result.cycles,
                ziegler_nichols: t.ziegler_nichols,
                steps: t.steps,
                tracking: t.tracking,
            },
            table_iv: r.table_iv.iter().map(|x| row(x, x.stats.mean)).collect(),
            table_iv_std: r.table_iv.iter().map(|x| row(x, x.stats.std)).collect(),
            claims: r
                .claims
                .iter()
                .map(|c| ClaimJson {
                    claim: c.claim.clone(),
                    holds: c.holds,
                    share_of_runs: c.share_of_runs,
                    required: c.required,
                })
                .collect(),
            wall_s: r.wall_s,
        })
    }
}

fn ci(i: &Interval) -> String {
    format!("{:>9.3}  [{:>9.3}, {:>9.3}]", i.value, i.ci_low, i.ci_high)
}

/// Table I: the identified model with its 99.7 % intervals, the fits, the valve compensation
/// and the controller's bounds Ωγ.
pub fn table_i(r: &StudyResult) -> String {
    let mut s = String::new();
    let Some(first) = r.seeds.first() else {
        return s;
    };
    let id = &first.identification;
    let e = &id.estimate;
    let n = r.seeds.len();
    let _ = writeln!(
        s,
        "TABLE I  Identified model (seed {}; 99.7 % intervals, noise-robust)",
        first.seed
    );
    let _ = writeln!(
        s,
        "  θ = b0/(s² + a1 s + a0)·Pv + d     method {:?}, {} SRIVC + {} refinement iterations",
        e.method, e.srivc_iterations, e.refine_iterations
    );
    let _ = writeln!(s, "  excitation    {}", r.placement.message());
    let _ = writeln!(s, "  a0 [1/s²]     {}", ci(&e.a0));
    let _ = writeln!(s, "  a1 [1/s]      {}", ci(&e.a1));
    let _ = writeln!(s, "  b0 [deg/kPa/s²]{}", ci(&e.b0));
    let _ = writeln!(s, "  d  [deg]      {}", ci(&e.offset));
    let _ = writeln!(
        s,
        "  ωn {:.3} Hz, ζ {:.3}, static gain {:.4} deg/kPa",
        e.model.natural_freq_hz(),
        e.model.damping(),
        e.model.static_gain()
    );
    let m = |f: &dyn Fn(&Identification) -> f64| {
        let v: Vec<f64> = r.seeds.iter().map(|s| f(&s.identification)).collect();
        let mu = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        (mu, sd, lo)
    };
    use crate::identification::Identification;
    for (name, f) in [
        (
            "fit, Data 1 estimation (first half)",
            &(|i: &Identification| i.estimate.fit_pct) as &dyn Fn(&Identification) -> f64,
        ),
        (
            "fit, Data 1 validation (second half)",
            &|i: &Identification| i.fit_data1_validation_pct,
        ),
        ("fit, Data 2 validation", &|i: &Identification| {
            i.fit_data2_pct
        }),
        ("a0 estimate", &|i: &Identification| i.estimate.a0.value),
        ("a1 estimate", &|i: &Identification| i.estimate.a1.value),
        ("b0 estimate", &|i: &Identification| i.estimate.b0.value),
    ] {
        let (mu, sd, lo) = m(f);
        let _ = writeln!(
            s,
            "  {name:<38} mean {mu:>9.3}  std {sd:>7.3}  min {lo:>9.3}   ({n} seeds)"
        );
    }
    let _ = writeln!(
        s,
        "  pressure tracking rms: Data 1 {:.2} kPa, Data 2 {:.2} kPa; RPF Data 1 {:.3}, Data 2 {:.3}",
        id.data1.tracking_rms_kpa(),
        id.data2.tracking_rms_kpa(),
        id.data1.signal.rpf(),
        id.data2.signal.rpf()
    );
    let c = &r.bench.compensation;
    let _ = writeln!(
        s,
        "  valve compensation over {} valve × pressure conditions:",
        c.conditions
    );
    for (name, v) in [
        ("kv", &c.kv),
        ("udz", &c.udz),
        ("u_min", &c.u_min),
        ("u_sat", &c.u_sat),
    ] {
        let _ = writeln!(
            s,
            "    {name:<6} {:.4}  [{:.4}, {:.4}]",
            v.mean, v.min, v.max
        );
    }
    let pn = &r.bench.pneumatic;
    let _ = writeln!(
        s,
        "  valve gains κ = R·T·Cf·Av/(Sp·V) from measured pressure [kPa·m²/kg] (T = {} K):",
        pn.temperature_k
    );
    for (name, k) in [("charge", &pn.charge), ("exhaust", &pn.exhaust)] {
        let _ = writeln!(
            s,
            "    {name:<8} {:.5}  [{:.5}, {:.5}] over {} conditions",
            k.nominal, k.min, k.max, k.conditions
        );
    }
    let g = &id.model;
    let _ = writeln!(
        s,
        "  controller bounds Ωγ (from {} windows, {} failed):",
        id.windows.len(),
        id.failed_windows
    );
    for j in 0..5 {
        let _ = writeln!(
            s,
            "    γ{} nominal {:>12.4}  [{:>12.4}, {:>12.4}]",
            j + 1,
            g.gamma_nominal[j],
            g.gamma_min[j],
            g.gamma_max[j]
        );
    }
    for w in id.warnings() {
        let _ = writeln!(s, "  warning: {w}");
    }
    let warned = r
        .seeds
        .iter()
        .filter(|seed| !seed.identification.warnings().is_empty())
        .count();
    if warned > 0 {
        let _ = writeln!(
            s,
            "  warning: Ωγ was narrowed to physical bounds in {warned} of {n} seeds"
        );
    }
    s
}

/// Table III: the controller parameters used.
pub fn table_iii(r: &StudyResult, configs: &ConfigSet) -> String {
    let mut s = String::new();
    let t = &r.tuning;
    let c = &configs.control;
    let _ = writeln!(s, "TABLE III  Controller parameters");
    let _ = writeln!(
        s,
        "  C1 PID  relay ±{:.0} % duty around {}° (hysteresis {}°): Ku {:.3} %/deg, Tu {:.4} s, a {:.3}° over {} cycles",
        100.0 * configs.control.relay.amplitude,
        configs.control.relay.setpoint_deg,
        configs.control.relay.hysteresis_deg,
        t.result.ku,
        t.result.tu_s,
        t.result.amplitude_deg,
        t.result.cycles
    );
    for (name, g) in [
        ("Ziegler–Nichols", &t.ziegler_nichols),
        ("refined T1/T2", &t.steps),
        ("refined T3/T4", &t.tracking),
    ] {
        let _ = writeln!(
            s,
            "          {name:<16} Kp {:>7.3}  Ki {:>8.3}  Kd {:>6.4}   (% duty, deg, s)",
            g.kp, g.ki, g.kd
        );
    }
    let _ = writeln!(
        s,
        "          derivative low-pass {} Hz, dead-zone compensation {}, anti-windup: conditional integration",
        c.pid.derivative_lowpass_hz, c.pid.deadzone_compensation
    );
    for (label, a) in [("C2 SMC", &c.smc), ("C3 ARC", &c.arc)] {
        let _ = writeln!(
            s,
            "  {label}  KS1 {} K1 {} K2 {}  ε1 {:e} ε2 {:e}  δ1 {} δ2 {}  w2 {}  Γ {:?}  mode {:?}",
            a.k_s1, a.k1, a.k2, a.eps1, a.eps2, a.delta1, a.delta2, a.w2, a.adaptation_rate, a.mode
        );
    }
    s
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "     -".to_string(), |x| format!("{x:>6.3}"))
}

/// Table IV: the indexes, mean (± std) over the seeds.
pub fn table_iv(r: &StudyResult) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "TABLE IV  Performance indexes, mean over {} seeds (± std); deg and % duty, first {} s excluded",
        r.seeds.len(),
        1
    );
    let _ = writeln!(
        s,
        "  {:<4} {:<7} {:>14} {:>14} {:>7} {:>7} {:>6} {:>6} {:>14} {:>14}",
        "traj", "ctrl", "L2[e]", "eM", "L2[u1]", "L2[u2]", "C[u1]", "C[u2]", "L2[qess]", "qessM"
    );
    for row in &r.table_iv {
        let (m, d) = (&row.stats.mean, &row.stats.std);
        let pm = |a: f64, b: f64| format!("{a:>6.3} ±{b:>5.3}");
        let pmo = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => pm(a, b),
            _ => format!("{:>14}", "-"),
        };
        let _ = writeln!(
            s,
            "  {:<4} {:<7} {} {} {:>7.2} {:>7.2} {:>6.3} {:>6.3} {} {}",
            row.trajectory,
            row.controller.label(),
            pm(m.l2_e_deg, d.l2_e_deg),
            pm(m.e_max_deg, d.e_max_deg),
            m.l2_u_pct[0],
            m.l2_u_pct[1],
            m.c_u[0],
            m.c_u[1],
            pmo(m.l2_qess_deg, d.l2_qess_deg),
            pmo(m.qess_max_deg, d.qess_max_deg),
        );
    }
    s
}

/// The paper's claims with whether they hold on the means and their share of single runs.
pub fn claims_text(r: &StudyResult) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "CLAIMS  (judged on the means over the {} of {} seeds that succeeded; share = single \
         runs in which it holds)",
        r.seeds.len(),
        r.seeds_run()
    );
    for c in &r.claims {
        let _ = writeln!(
            s,
            "  {:<5} {:>5.0} %  {}{}",
            if c.holds { "holds" } else { "FAILS" },
            100.0 * c.share_of_runs,
            c.claim,
            if c.required { "" } else { "  (reported)" }
        );
    }
    let required = r.claims.iter().filter(|c| c.required).count();
    let held = r.claims.iter().filter(|c| c.required && c.holds).count();
    let _ = writeln!(s, "  {held} of {required} required claims hold");
    for t in r.reach.unreachable() {
        let _ = writeln!(s, "  not judged on {}: unreachable", t.trajectory);
    }
    s
}

/// What the actuator can reach (the static map's extent and each trajectory's verdict); the
/// study prints it before the runs.
pub fn reach_text(reach: &crate::reach::ReachReport) -> String {
    let mut s = String::new();
    let map = &reach.map;
    let (first, last) = (map.points.first(), map.points.last());
    let _ = writeln!(
        s,
        "REACH  static map from a pressure staircase: {} levels, {:.1}–{:.1} kPa → {:.1}–{:.1}°; \
         supply {:.1} kPa measured; valve driver's limit {} kPa",
        map.points.len(),
        first.map_or(f64::NAN, |p| p.pressure_kpa),
        last.map_or(f64::NAN, |p| p.pressure_kpa),
        first.map_or(f64::NAN, |p| p.angle_deg),
        last.map_or(f64::NAN, |p| p.angle_deg),
        map.supply_kpa,
        reach.pressure_limit_kpa
    );
    if let Some(level) = map.unreached_level_kpa {
        let _ = writeln!(
            s,
            "  the staircase could not hold {level} kPa (the supply is too low for it)"
        );
    }
    for t in &reach.trajectories {
        let skipped = if t.is_reachable() {
            ""
        } else {
            " — skipped: not run, not judged"
        };
        let _ = writeln!(s, "  {}{skipped}", t.message());
    }
    s
}

/// Where Data 1 and Data 2 lie in pressure and where that came from; the study prints it
/// after [`reach_text`].
pub fn placement_text(placement: &crate::placement::Placement) -> String {
    format!("EXCITATION  {}\n", placement.message())
}

/// The seeds the study went on without.
pub fn failures_text(r: &StudyResult) -> String {
    let mut s = String::new();
    if r.failures.is_empty() {
        return s;
    }
    let _ = writeln!(
        s,
        "FAILED SEEDS  {} of {} (left out of the tables and the claims)",
        r.failures.len(),
        r.seeds_run()
    );
    for f in &r.failures {
        let _ = writeln!(s, "  {f}");
    }
    s
}

/// One indexes row for text output of a single run.
pub fn run_text(kind: ControllerKind, run: &TrackingRun) -> String {
    let i = &run.indexes;
    format!(
        "{} on {} ({:.1} s simulated): L2[e] {:.4}°  eM {:.4}°  L2[u1] {:.2} %  L2[u2] {:.2} %  C[u1] {:.4}  C[u2] {:.4}  L2[qess] {}  qessM {}",
        kind.label(),
        run.trajectory,
        run.simulated_s,
        i.l2_e_deg,
        i.e_max_deg,
        i.l2_u_pct[0],
        i.l2_u_pct[1],
        i.c_u[0],
        i.c_u[1],
        opt(i.l2_qess_deg),
        opt(i.qess_max_deg)
    )
}

/// Write rows as CSV with a header from the row type's field names.
pub fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<(), StudyError> {
    let io = |e: csv::Error| StudyError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    };
    let file = frsba_config::private::create_file(path).map_err(|source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut w = csv::Writer::from_writer(file);
    for row in rows {
        w.serialize(row).map_err(io)?;
    }
    w.flush().map_err(|source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Write a JSON value, pretty.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), StudyError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| StudyError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    frsba_config::private::write(path, text + "\n").map_err(|source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// `dir` and its missing parents, owner-only (`frsba_config::private`).
pub fn create_dir(dir: &Path) -> Result<(), StudyError> {
    frsba_config::private::create_dir_all(dir).map_err(|source| StudyError::Io {
        path: dir.to_path_buf(),
        source,
    })
}

/// A run's log as CSV.
pub fn write_run_csv(path: &Path, log: &[LogRow]) -> Result<(), StudyError> {
    write_csv(path, log)
}

//! `frsba bench --long-run`: does tracking stay as good over half an hour as over a minute?
//!
//! The plant of `comparison.first_seed` is identified and relay-tuned exactly as `frsba run`
//! does it (`identified`: Data 1/Data 2 on the simulated rig, the model from measurements only),
//! then ARC and SMC track every trajectory of the comparison for `--minutes` of simulated time
//! on a fresh rig each, with `tracking_run` — the function `frsba run --duration-s` calls. How a
//! trajectory goes on past its own length is `frsba run --duration-s`'s too for the sine (T3)
//! and the multi-sine (T4): their formulas are periodic and simply continue. A steps trajectory
//! (T1, T2) holds its last level there, which would make a long run one long hold; here it is
//! repeated instead: cycle k is the file's steps shifted by k·duration_s, preceded at
//! k·duration_s by the way back to `initial_deg` — back-to-back steps, each no larger than the
//! file's largest and with its `transition_s`, so no faster than the way up (T1: 60 → 40 → 20°
//! in 1 s, T2: 65 → 50 → 35 → 20° in 1.5 s). A single step back (40° or 45° in 0.5 s) was
//! measured first: the exhaust cannot follow it, and its error (eM ≈ 12–16°, L2[e] ≈ 1.2–1.6°
//! for both controllers) hid everything else in the windows.
//!
//! From each run's log: L2[e] and eM over consecutive windows of `--window-minutes`, over the
//! window that starts a minute in (the adaptation's first transient left out), and over the
//! whole run (the study's indexes, first `skip_s` left out). Written to
//! `benchmarks/long-run.json` (`--write`).

use anyhow::{Context as _, Result, bail};
use frsba_signal::{
    IndexAccumulator, IndexSample, StepConfig, StepsConfig, Trajectory, TrajectoryConfig,
    TrajectoryFile,
};
use frsba_study::claims::ControllerKind;
use frsba_study::closed_loop::LogRow;
use frsba_study::outputs;
use frsba_study::study::{plant_with_seed, tracking_run};
use serde::Serialize;
use std::time::Instant;

use crate::cli::*;
use crate::output::*;
use crate::run::identified;

/// L2[e] and eM over one stretch of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct Window {
    pub(crate) from_min: f64,
    pub(crate) to_min: f64,
    #[serde(rename = "L2_e")]
    pub(crate) l2_e_deg: f64,
    #[serde(rename = "eM")]
    pub(crate) e_max_deg: f64,
    /// γ̂ at the window's last sample.
    pub(crate) gamma_hat_end: [f64; 5],
}

/// The indexes of the rows with `from_s ≤ time_s < to_s` (the first `skip_s` of the run left
/// out, as in the study); None when no row falls inside.
pub(crate) fn window(log: &[LogRow], from_s: f64, to_s: f64, skip_s: f64) -> Option<Window> {
    let start = log.partition_point(|r| r.time_s < from_s);
    let end = log.partition_point(|r| r.time_s < to_s);
    let rows = log.get(start..end)?;
    let last = rows.last()?;
    let mut acc = IndexAccumulator::new(skip_s);
    for r in rows {
        acc.push(&IndexSample {
            time_s: r.time_s,
            error_deg: r.angle_deg - r.reference_deg,
            duty: [r.duty_charge, r.duty_exhaust],
            quasi_steady: false,
        });
    }
    let i = acc.finish();
    Some(Window {
        from_min: from_s / 60.0,
        to_min: to_s / 60.0,
        l2_e_deg: i.l2_e_deg,
        e_max_deg: i.e_max_deg,
        gamma_hat_end: [
            last.gamma1,
            last.gamma2,
            last.gamma3,
            last.gamma4,
            last.gamma5,
        ],
    })
}

/// A steps trajectory repeated until `duration_s` (module docs); other kinds as they are.
pub(crate) fn repeated(
    name: &str,
    config: &TrajectoryConfig,
    duration_s: f64,
) -> Result<Trajectory> {
    let TrajectoryConfig::Steps(c) = config else {
        return Ok(Trajectory::from_config(name, config)?);
    };
    let period_s = c.duration_s;
    let cycles = (duration_s / period_s).ceil().max(1.0) as usize;
    let last_deg = c.steps.last().map_or(c.initial_deg, |s| s.to_deg);
    // The way back: back-to-back steps no larger than the file's largest, one transition each.
    let mut largest_deg = 0.0f64;
    let mut level = c.initial_deg;
    for s in &c.steps {
        largest_deg = largest_deg.max((s.to_deg - level).abs());
        level = s.to_deg;
    }
    let back = if largest_deg > 0.0 {
        ((last_deg - c.initial_deg).abs() / largest_deg).ceil() as usize
    } else {
        0
    };
    let first_at_s = c.steps.first().map_or(period_s, |s| s.at_s);
    if back as f64 * c.transition_s > first_at_s {
        bail!(
            "{name}: the way back to initial_deg = {} takes {back} transitions of {} s, more than the {first_at_s} s before the first step",
            c.initial_deg,
            c.transition_s
        );
    }
    let mut steps = Vec::with_capacity(cycles * (c.steps.len() + back));
    for k in 0..cycles {
        let shift_s = k as f64 * period_s;
        if k > 0 {
            for i in 1..=back {
                let share = i as f64 / back as f64;
                steps.push(StepConfig {
                    at_s: shift_s + (i - 1) as f64 * c.transition_s,
                    to_deg: last_deg + share * (c.initial_deg - last_deg),
                });
            }
        }
        steps.extend(c.steps.iter().map(|s| StepConfig {
            at_s: s.at_s + shift_s,
            to_deg: s.to_deg,
        }));
    }
    let long = TrajectoryConfig::Steps(StepsConfig {
        initial_deg: c.initial_deg,
        steps,
        transition_s: c.transition_s,
        duration_s: cycles as f64 * period_s,
    });
    Trajectory::from_config(name, &long)
        .with_context(|| format!("{name} repeated for {duration_s} s"))
}

#[derive(Debug, Serialize)]
struct LongRun {
    trajectory: String,
    controller: String,
    simulated_s: f64,
    wall_s: f64,
    /// The whole run's indexes (first skip_s left out).
    #[serde(rename = "L2_e")]
    l2_e_deg: f64,
    #[serde(rename = "eM")]
    e_max_deg: f64,
    windows: Vec<Window>,
    /// From a minute in, one window long.
    settled_first_window: Option<Window>,
    /// L2[e] of the last window over that of `settled_first_window`.
    last_over_settled_first: Option<f64>,
}

/// ARC against SMC on one trajectory.
#[derive(Debug, Serialize)]
struct Comparison {
    trajectory: String,
    #[serde(rename = "arc_L2_e")]
    arc_l2_e_deg: f64,
    #[serde(rename = "smc_L2_e")]
    smc_l2_e_deg: f64,
    #[serde(rename = "arc_eM")]
    arc_e_max_deg: f64,
    #[serde(rename = "smc_eM")]
    smc_e_max_deg: f64,
    arc_below_smc: bool,
    arc_last_over_settled_first: Option<f64>,
    smc_last_over_settled_first: Option<f64>,
}

pub(crate) fn run(args: &BenchArgs) -> Result<()> {
    let minutes = args.minutes;
    let window_min = args.window_minutes;
    if !(minutes.is_finite() && minutes > 0.0 && minutes <= 600.0) {
        bail!("--minutes {minutes}: must be in (0, 600]");
    }
    if !(window_min.is_finite() && window_min > 0.0 && window_min <= minutes) {
        bail!("--window-minutes {window_min}: must be in (0, --minutes = {minutes}]");
    }
    let configs = args.config.load()?;
    let dir = args.config.dir();
    let file: TrajectoryFile = frsba_config::load(&dir.join("trajectories.toml"))?;
    let study = &configs.study;
    let seed = study.comparison.first_seed;
    let skip_s = study.comparison.skip_s;
    let duration_s = minutes * 60.0;
    let window_s = window_min * 60.0;
    let (id, tuning) = identified(&configs, seed)?;
    for w in id.warnings() {
        eprintln!("frsba bench: warning: {w}");
    }
    let plant = plant_with_seed(&configs.plant, seed);
    let mut runs = Vec::new();
    let mut comparisons = Vec::new();
    for name in &study.comparison.trajectories {
        let (key, config) = file
            .trajectories
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .with_context(|| format!("trajectories.toml has no {name}"))?;
        let trajectory = repeated(key, config, duration_s)?;
        let mut l2 = [f64::NAN; 2];
        let mut e_max = [f64::NAN; 2];
        let mut ratios = [None; 2];
        for (i, kind) in [ControllerKind::Arc, ControllerKind::Smc]
            .into_iter()
            .enumerate()
        {
            let started = Instant::now();
            let run = tracking_run(
                kind,
                &configs,
                &plant,
                &id.model,
                &tuning,
                &trajectory,
                duration_s,
            )?;
            let wall_s = started.elapsed().as_secs_f64();
            let count = (run.simulated_s / window_s).round().max(1.0) as usize;
            let windows: Vec<Window> = (0..count)
                .filter_map(|w| {
                    let from = w as f64 * window_s;
                    window(&run.log, from, from + window_s, skip_s)
                })
                .collect();
            let settled = (run.simulated_s >= 60.0 + window_s)
                .then(|| window(&run.log, 60.0, 60.0 + window_s, skip_s))
                .flatten();
            let ratio = settled
                .zip(windows.last())
                .map(|(first, last)| last.l2_e_deg / first.l2_e_deg);
            eprintln!(
                "long run: {:<3} {}: L2[e] {:.3}° eM {:.2}° over {:.0} min; per window {}",
                kind.name(),
                key,
                run.indexes.l2_e_deg,
                run.indexes.e_max_deg,
                run.simulated_s / 60.0,
                windows
                    .iter()
                    .map(|w| format!("{:.3}", w.l2_e_deg))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            l2[i] = run.indexes.l2_e_deg;
            e_max[i] = run.indexes.e_max_deg;
            ratios[i] = ratio;
            runs.push(LongRun {
                trajectory: key.clone(),
                controller: kind.name().to_string(),
                simulated_s: run.simulated_s,
                wall_s,
                l2_e_deg: run.indexes.l2_e_deg,
                e_max_deg: run.indexes.e_max_deg,
                windows,
                settled_first_window: settled,
                last_over_settled_first: ratio,
            });
        }
        comparisons.push(Comparison {
            trajectory: key.clone(),
            arc_l2_e_deg: l2[0],
            smc_l2_e_deg: l2[1],
            arc_e_max_deg: e_max[0],
            smc_e_max_deg: e_max[1],
            arc_below_smc: l2[0] < l2[1],
            arc_last_over_settled_first: ratios[0],
            smc_last_over_settled_first: ratios[1],
        });
    }
    let json = serde_json::json!({
        "created": outputs::timestamp(),
        "what": "ARC and SMC tracking each trajectory for the whole duration on a fresh rig, after the identification of the same simulated plant (measurements only); steps trajectories repeated cycle after cycle, sine and multi-sine continued; L2[e] and eM (deg) per window",
        "seed": seed,
        "minutes": minutes,
        "window_minutes": window_min,
        "skip_s": skip_s,
        "arc": configs.control.arc,
        "model_gamma_nominal": id.model.gamma_nominal,
        "model_gamma_min": id.model.gamma_min,
        "model_gamma_max": id.model.gamma_max,
        "comparisons": comparisons,
        "runs": runs,
    });
    if let Some(path) = &args.write {
        write_json_file(path, &json)?;
        println!("bench: wrote {}", path.display());
    } else {
        println!("{}", serde_json::to_string_pretty(&json)?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(time_s: f64, error_deg: f64) -> LogRow {
        LogRow {
            time_s,
            reference_deg: 30.0,
            angle_deg: 30.0 + error_deg,
            angle_true_deg: None,
            rate_dps: 0.0,
            pressure_kpa: 0.0,
            pressure_true_kpa: None,
            supply_kpa: 0.0,
            desired_pressure_kpa: 0.0,
            duty_charge: 0.0,
            duty_exhaust: 0.0,
            mode: 3,
            gamma1: time_s,
            gamma2: 0.0,
            gamma3: 0.0,
            gamma4: 0.0,
            gamma5: 0.0,
        }
    }

    #[test]
    fn a_window_holds_its_rows_only_and_skips_the_runs_first_second() {
        // 1 Hz rows, error = 1 before 10 s, 3 from 10 s on; 2 in the first second.
        let log: Vec<LogRow> = (0..20)
            .map(|t| {
                let t = f64::from(t);
                row(
                    t,
                    if t < 1.0 {
                        50.0
                    } else if t < 10.0 {
                        1.0
                    } else {
                        3.0
                    },
                )
            })
            .collect();
        let first = window(&log, 0.0, 10.0, 1.0).unwrap();
        assert_eq!(first.l2_e_deg, 1.0);
        assert_eq!(first.e_max_deg, 1.0);
        assert_eq!(first.gamma_hat_end[0], 9.0);
        let second = window(&log, 10.0, 20.0, 1.0).unwrap();
        assert_eq!((second.l2_e_deg, second.e_max_deg), (3.0, 3.0));
        let across = window(&log, 5.0, 15.0, 1.0).unwrap();
        assert!((across.l2_e_deg - 5.0f64.sqrt()).abs() < 1e-12);
        assert!(window(&log, 30.0, 40.0, 1.0).is_none());
    }

    #[test]
    fn a_repeated_steps_trajectory_starts_every_cycle_from_its_initial_level() {
        let config = TrajectoryConfig::Steps(StepsConfig {
            initial_deg: 20.0,
            steps: vec![
                StepConfig {
                    at_s: 2.0,
                    to_deg: 40.0,
                },
                StepConfig {
                    at_s: 8.0,
                    to_deg: 60.0,
                },
            ],
            transition_s: 0.5,
            duration_s: 15.0,
        });
        let once = Trajectory::from_config("T1", &config).unwrap();
        let long = repeated("T1", &config, 100.0).unwrap();
        assert_eq!(long.name(), "T1");
        assert!(long.duration_s() >= 100.0);
        for k in 0..6 {
            for t in [1.0, 1.9, 3.0, 7.9, 9.0, 14.9] {
                let shifted = long.sample(t + 15.0 * f64::from(k));
                let a = once.sample(t);
                assert!(
                    (shifted.angle_deg - a.angle_deg).abs() < 1e-9,
                    "cycle {k}, t {t}: {} vs {}",
                    shifted.angle_deg,
                    a.angle_deg
                );
            }
        }
        // The way back, 60° → 20°: two back-to-back steps of 20° (the largest of the file's),
        // no faster than the way up, no jump between two samples.
        let peak_rate = |from: f64| {
            (0..=200)
                .map(|i| long.sample(from + f64::from(i) * 0.005).rate_dps.abs())
                .fold(0.0, f64::max)
        };
        assert!((peak_rate(15.0) - peak_rate(2.0)).abs() < 1e-9);
        assert_eq!(long.sample(15.5).angle_deg, 40.0);
        assert_eq!(long.sample(16.0).angle_deg, 20.0);
        let mut previous = long.sample(14.99).angle_deg;
        for i in 0..300 {
            let a = long.sample(15.0 + f64::from(i) * 0.005).angle_deg;
            assert!((a - previous).abs() < 1.0, "jump at {i}");
            previous = a;
        }
    }
}

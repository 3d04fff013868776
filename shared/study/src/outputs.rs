//! Files a study or a run leaves in its output directory: CSVs of every logged run, the model
//! file, the JSON, and figures like the paper's Figs. 3–6. Also the closed-loop benchmark.

use std::path::Path;
use std::time::Instant;

use frsba_ident::ModelFile;
use serde::Serialize;

use crate::StudyError;
use crate::claims::ControllerKind;
use crate::closed_loop::{LogRow, TrackingRun};
use crate::config::ConfigSet;
use crate::figures::{PALETTE, Panel, Series, draw};
use crate::report::{RunJson, StudyJson, create_dir, write_csv, write_json};
use crate::study::{StudyResult, plant_with_seed, tracking_run};
use crate::{identification, tuning};

/// UTC time now as `YYYY-MM-DDTHH:MM:SSZ` (for the model file's `created`).
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn series(log: &[LogRow], label: &str, color: usize, f: impl Fn(&LogRow) -> f64) -> Series {
    Series::new(
        label,
        log.iter().map(|r| (r.time_s, f(r))).collect(),
        PALETTE[color % PALETTE.len()],
    )
}

#[derive(Debug, Serialize)]
struct IndexRow<'a> {
    seed: u64,
    controller: &'a str,
    trajectory: &'a str,
    #[serde(rename = "L2_e")]
    l2_e: f64,
    #[serde(rename = "eM")]
    e_max: f64,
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
    qess_max: Option<f64>,
}

#[derive(Debug, Serialize)]
struct BenchRow {
    valve: usize,
    chamber_kpa: f64,
    duty: f64,
    virtual_duty: f64,
}

#[derive(Debug, Serialize)]
struct IdentRow {
    time_s: f64,
    desired_pressure_kpa: f64,
    pressure_kpa: f64,
    angle_deg: f64,
    model_angle_deg: f64,
}

fn ident_rows(log: &[LogRow], model: &[f64]) -> Vec<IdentRow> {
    log.iter()
        .zip(model)
        .map(|(r, &m)| IdentRow {
            time_s: r.time_s,
            desired_pressure_kpa: r.desired_pressure_kpa,
            pressure_kpa: r.pressure_kpa,
            angle_deg: r.angle_deg,
            model_angle_deg: m,
        })
        .collect()
}

/// Everything `frsba study --out DIR` writes.
pub fn write_study(dir: &Path, r: &StudyResult, json: &StudyJson) -> Result<(), StudyError> {
    let runs_dir = dir.join("runs");
    create_dir(&runs_dir)?;
    write_json(&dir.join("study.json"), json)?;
    let mut rows = Vec::new();
    for s in &r.seeds {
        for (kind, run) in &s.runs {
            let i = &run.indexes;
            rows.push(IndexRow {
                seed: s.seed,
                controller: kind.name(),
                trajectory: &run.trajectory,
                l2_e: i.l2_e_deg,
                e_max: i.e_max_deg,
                l2_u1: i.l2_u_pct[0],
                l2_u2: i.l2_u_pct[1],
                c_u1: i.c_u[0],
                c_u2: i.c_u[1],
                l2_qess: i.l2_qess_deg,
                qess_max: i.qess_max_deg,
            });
        }
    }
    write_csv(&dir.join("indexes.csv"), &rows)?;
    let bench: Vec<BenchRow> = r
        .bench
        .curves
        .iter()
        .flat_map(|c| {
            c.points.iter().map(|&(duty, v)| BenchRow {
                valve: c.valve,
                chamber_kpa: c.chamber_kpa,
                duty,
                virtual_duty: v,
            })
        })
        .collect();
    write_csv(&dir.join("valve_bench.csv"), &bench)?;
    write_csv(&dir.join("relay.csv"), &r.tuning.log)?;
    // Only the first seed keeps its logs; when it failed there are none to write.
    let Some(first) = logged_seed(r) else {
        return Ok(());
    };
    for (kind, run) in &first.runs {
        write_csv(
            &runs_dir.join(format!("{}_{}.csv", run.trajectory, kind.name())),
            &run.log,
        )?;
    }
    let id = &first.identification;
    write_csv(
        &dir.join("data1.csv"),
        &ident_rows(&id.data1.log, &id.simulated_data1),
    )?;
    write_csv(
        &dir.join("data2.csv"),
        &ident_rows(&id.data2.log, &id.simulated_data2),
    )?;
    id.model_file
        .save(&dir.join("model.toml"))
        .map_err(|source| StudyError::Ident {
            stage: "model file",
            source,
        })?;
    figures(dir, r)
}

/// The seed whose logs were kept (the study's first), if it succeeded.
fn logged_seed(r: &StudyResult) -> Option<&crate::study::SeedResult> {
    r.seeds
        .first()
        .filter(|s| !s.identification.data1.log.is_empty())
}

fn figures(dir: &Path, r: &StudyResult) -> Result<(), StudyError> {
    let Some(first) = logged_seed(r) else {
        return Ok(());
    };
    let id = &first.identification;
    let model_series = |log: &[LogRow], model: &[f64]| {
        Series::new(
            "model",
            log.iter().zip(model).map(|(r, &m)| (r.time_s, m)).collect(),
            PALETTE[1],
        )
    };
    draw(
        &dir.join("fig3_identification.png"),
        &format!(
            "Fig. 3  Excitation tracking and model validation (fits {:.2} % / {:.2} %)",
            id.fit_data1_validation_pct, id.fit_data2_pct
        ),
        2,
        2,
        &[
            Panel::new(
                "(a) [0, 1] Hz excitation tracking (Data 1)",
                "time [s]",
                "Pv [kPa]",
            )
            .with(series(&id.data1.log, "Pvd", 0, |r| r.desired_pressure_kpa))
            .with(series(&id.data1.log, "Pv", 1, |r| r.pressure_kpa)),
            Panel::new(
                "(b) [0, 0.5] Hz excitation tracking (Data 2)",
                "time [s]",
                "Pv [kPa]",
            )
            .with(series(&id.data2.log, "Pvd", 0, |r| r.desired_pressure_kpa))
            .with(series(&id.data2.log, "Pv", 1, |r| r.pressure_kpa)),
            Panel::new(
                "(c) model output, Data 1 (estimation 0-60 s, validation 60-120 s)",
                "time [s]",
                "θ [deg]",
            )
            .with(series(&id.data1.log, "measured", 0, |r| r.angle_deg))
            .with(model_series(&id.data1.log, &id.simulated_data1)),
            Panel::new(
                "(d) model output, Data 2 (validation)",
                "time [s]",
                "θ [deg]",
            )
            .with(series(&id.data2.log, "measured", 0, |r| r.angle_deg))
            .with(model_series(&id.data2.log, &id.simulated_data2)),
        ],
    )?;
    let valve_panel = |valve: usize, title: &str| {
        let mut p = Panel::new(title, "commanded duty u", "virtual duty v");
        for (i, c) in r
            .bench
            .curves
            .iter()
            .filter(|c| c.valve == valve)
            .enumerate()
        {
            p = p.with(Series::new(
                format!("{:.0} kPa", c.chamber_kpa),
                c.points.clone(),
                PALETTE[(i + 1) % PALETTE.len()],
            ));
        }
        let comp = &r.bench.compensation;
        let line = (0..=100)
            .map(|i| f64::from(i) / 100.0)
            .filter(|&u| u >= comp.u_min.mean && u <= comp.u_sat.mean)
            .map(|u| (u, comp.kv.mean * (u - comp.udz.mean)))
            .collect();
        p.with(Series::new(
            format!("fit kv {:.3}, udz {:.3}", comp.kv.mean, comp.udz.mean),
            line,
            PALETTE[0],
        ))
    };
    draw(
        &dir.join("fig4_valve_compensation.png"),
        "Fig. 4  Valve characteristic v(u) over pressure conditions",
        1,
        2,
        &[
            valve_panel(0, "(a) charging valve"),
            valve_panel(1, "(b) exhaust valve"),
        ],
    )?;
    let trajectories: Vec<&str> =
        first
            .runs
            .iter()
            .map(|(_, r)| r.trajectory.as_str())
            .fold(Vec::new(), |mut v, t| {
                if !v.contains(&t) {
                    v.push(t);
                }
                v
            });
    let mut tracking = Vec::new();
    let mut errors = Vec::new();
    let mut modes = Vec::new();
    let mut duties = Vec::new();
    for (j, t) in trajectories.iter().enumerate() {
        let letter = |k: usize| char::from(b'a' + k as u8);
        let mut p = Panel::new(format!("({}) {t}", letter(j)), "time [s]", "θ [deg]");
        let mut e = Panel::new(
            format!("({}) {t} error", letter(j + trajectories.len())),
            "time [s]",
            "e [deg]",
        );
        if let Some(run) = first.run(ControllerKind::Arc, t) {
            p = p.with(series(&run.log, "reference", 0, |r| r.reference_deg));
            modes.push(
                Panel::new(format!("({}) {t} ARC mode", letter(j)), "time [s]", "mode")
                    .with(series(&run.log, "mode", 2, |r| f64::from(r.mode))),
            );
            duties.push(
                Panel::new(
                    format!("({}) {t} ARC duty", letter(j + trajectories.len())),
                    "time [s]",
                    "duty [%]",
                )
                .with(series(&run.log, "u1 charge", 1, |r| 100.0 * r.duty_charge))
                .with(series(&run.log, "-u2 exhaust", 2, |r| {
                    -100.0 * r.duty_exhaust
                })),
            );
        }
        for (c, kind) in ControllerKind::ALL.into_iter().enumerate() {
            if let Some(run) = first.run(kind, t) {
                p = p.with(series(&run.log, kind.label(), c + 1, |r| r.angle_deg));
                e = e.with(series(&run.log, kind.label(), c + 1, |r| {
                    r.angle_deg - r.reference_deg
                }));
            }
        }
        tracking.push(p);
        errors.push(e);
    }
    let cols = trajectories.len().max(1);
    tracking.extend(errors);
    draw(
        &dir.join("fig5_tracking.png"),
        "Fig. 5  Bending-angle tracking, C1 PID / C2 SMC / C3 ARC",
        2,
        cols,
        &tracking,
    )?;
    modes.extend(duties);
    draw(
        &dir.join("fig6_arc_mode_duty.png"),
        "Fig. 6  ARC working mode (1 charge, 2 exhaust, 3 hold) and duty",
        2,
        cols,
        &modes,
    )?;
    Ok(())
}

/// Everything `frsba run --out DIR` writes.
pub fn write_run(
    dir: &Path,
    run: &TrackingRun,
    json: &RunJson,
    model: &ModelFile,
) -> Result<(), StudyError> {
    create_dir(dir)?;
    write_csv(&dir.join("run.csv"), &run.log)?;
    write_json(&dir.join("run.json"), json)?;
    model
        .save(&dir.join("model.toml"))
        .map_err(|source| StudyError::Ident {
            stage: "model file",
            source,
        })?;
    draw_run(&dir.join("run.png"), run, json)
}

/// The tracking run's figure: angle and reference, pressure and desired pressure, duties.
pub fn draw_run(path: &Path, run: &TrackingRun, json: &RunJson) -> Result<(), StudyError> {
    draw(
        path,
        &format!("{} on {}", json.controller.label(), run.trajectory),
        3,
        1,
        &[
            Panel::new("angle", "time [s]", "θ [deg]")
                .with(series(&run.log, "reference", 0, |r| r.reference_deg))
                .with(series(&run.log, "measured", 1, |r| r.angle_deg)),
            Panel::new("pressure", "time [s]", "Pv [kPa]")
                .with(series(&run.log, "Pv", 1, |r| r.pressure_kpa))
                .with(series(&run.log, "Pvd", 0, |r| r.desired_pressure_kpa)),
            Panel::new("duty", "time [s]", "duty [%]")
                .with(series(&run.log, "u1 charge", 1, |r| 100.0 * r.duty_charge))
                .with(series(&run.log, "-u2 exhaust", 2, |r| {
                    -100.0 * r.duty_exhaust
                })),
        ],
    )?;
    Ok(())
}

/// One benchmark measurement.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRun {
    pub controller: &'static str,
    pub trajectory: String,
    pub simulated_s: f64,
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub speedup: f64,
}

/// `frsba bench` results.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResults {
    pub created: String,
    pub cpu: String,
    pub what: &'static str,
    pub integrator_max_step_s: f64,
    pub runs: Vec<BenchRun>,
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// In-process closed-loop speed on one thread: every controller tracks every trajectory,
/// repeated until `duration_s` simulated seconds; the plant is the configured one (PWM
/// switching and valve delays simulated, sensors and acquisition included). Identification and
/// relay tuning run first and are not timed.
pub fn closed_loop_bench(configs: &ConfigSet, duration_s: f64) -> Result<BenchResults, StudyError> {
    let study = &configs.study;
    let plant = plant_with_seed(&configs.plant, study.comparison.first_seed);
    let bench = identification::valve_bench_of(configs)?;
    let id = identification::identify_plant(configs, &plant, &bench, &timestamp())?;
    let tuning = tuning::relay_tuning(configs, &plant)?;
    let mut runs = Vec::new();
    for name in &study.comparison.trajectories {
        let Some(trajectory) = configs.trajectories.get(name) else {
            continue;
        };
        for kind in ControllerKind::ALL {
            let started = Instant::now();
            let mut simulated_s = 0.0;
            while simulated_s < duration_s {
                let run = tracking_run(
                    kind,
                    configs,
                    &plant,
                    &id.model,
                    &tuning,
                    trajectory,
                    trajectory.duration_s(),
                )?;
                simulated_s += run.simulated_s;
            }
            let wall_s = started.elapsed().as_secs_f64();
            runs.push(BenchRun {
                controller: kind.name(),
                trajectory: trajectory.name().to_string(),
                simulated_s,
                wall_s,
                speedup: simulated_s / wall_s,
            });
        }
    }
    Ok(BenchResults {
        created: timestamp(),
        cpu: cpu_model(),
        what: "in-process closed loop, one thread: controller + acquisition + sensors + 60 Hz PWM + event-aligned RK4 plant, per-sample logging",
        integrator_max_step_s: configs.plant.integrator.max_step_s,
        runs,
    })
}

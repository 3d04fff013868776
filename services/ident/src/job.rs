//! The `ident` service's job, the main job of `frsba up`: identify the plant through the running
//! pipeline (valve bench, reachability staircase, Data 1/Data 2 excitation, SRIVC, the model
//! file), tune the PID by relay, then track one trajectory with the chosen controller and report
//! the indexes. Every experiment is an episode of the pipeline: in lockstep on the simulated rig,
//! in real time on a rig of real or emulated hardware.

use std::path::PathBuf;

use frsba_stages::ControllerKind;
use frsba_study::closed_loop::TrackingRun;
use frsba_study::identification::{Identification, identify_plant_with, valve_bench};
use frsba_study::report::RunJson;
use frsba_study::runner::Runner;
use frsba_study::tuning::RelayTuning;
use frsba_study::{ConfigSet, StudyError, outputs};
use frsba_wire::{Bus, BusError, FitSample, SourceId, topic};
use iceoryx2::service::ipc;

use frsba_orchestrator::OrchestratorError;
use frsba_orchestrator::runner::IpcRunner;

/// Why the job stopped.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// What a rig of real (or emulated) hardware cannot do yet, or at all.
    #[error("rig `{rig}`: {what}")]
    Rig { rig: String, what: &'static str },
    #[error("--model {}", path.display())]
    Model {
        path: PathBuf,
        #[source]
        source: frsba_ident::IdentError,
    },
    #[error("--trajectory {name}: no such trajectory (known: {known})")]
    UnknownTrajectory { name: String, known: String },
    #[error("cannot publish the fit")]
    Publish(#[from] BusError),
    /// The identification, the relay or the tracking run (the orchestrator's errors among
    /// them, as the study's `Runner` returns them).
    #[error(transparent)]
    Study(#[from] StudyError),
}

/// One path for the orchestrator's errors: the one they take through the study's `Runner`.
impl From<OrchestratorError> for JobError {
    fn from(e: OrchestratorError) -> Self {
        Self::Study(e.into())
    }
}

/// What the job runs.
#[derive(Debug, Clone)]
pub struct Job {
    pub controller: ControllerKind,
    pub trajectory: String,
    /// Tracking duration, s (default: the trajectory's own).
    pub duration_s: Option<f64>,
    pub seed: u64,
    pub out: Option<PathBuf>,
    pub json: Option<PathBuf>,
    /// Track in real time (200 Hz on CLOCK_MONOTONIC) instead of lockstep. Identification and
    /// relay tuning run in lockstep on the simulated rig, in real time on hardware.
    pub realtime: bool,
    /// Control with this model file instead of identifying the plant first (on a hardware
    /// rig, required).
    pub model: Option<PathBuf>,
    /// Print a progress line (simulated time, %, ETA) twice a second while an episode runs.
    pub progress: bool,
    /// Fault injection of the job's own process (docs/faults.md).
    pub fault: frsba_wire::fault::Injector,
}

/// The run JSON of the job: the shape of `frsba run --json`.
#[derive(Debug, serde::Serialize)]
pub struct JobJson {
    #[serde(flatten)]
    pub run: RunJson,
    pub deadline_misses: u64,
    pub latency_us: Option<frsba_orchestrator::orchestrator::Latency>,
    pub wall_s: f64,
    /// Processes of the chain replaced during the job (restarted or swapped), where the run
    /// resumed (tracking) or started again (identification episodes).
    pub restarts: Vec<frsba_orchestrator::orchestrator::Restart>,
}

/// Everything the job produced.
#[derive(Debug)]
pub struct JobResult {
    /// None when the job controlled with a given model file.
    pub identification: Option<Identification>,
    /// None on a hardware rig unless the controller is PID (the relay takes time there).
    pub tuning: Option<RelayTuning>,
    pub run: TrackingRun,
    pub json: RunJson,
}

/// Publish Data 1 and Data 2 with the identified model's simulated output (topic `FIT`), pairing
/// the pressure of sample k with the angle read `lag` samples later, as the fit did.
fn publish_fit(
    out: &frsba_wire::Outbox<ipc::Service, FitSample>,
    id: &Identification,
    lag: usize,
    sample_hz: f64,
) -> Result<(), BusError> {
    for (record, data, simulated, fit_pct) in [
        (
            1u8,
            &id.data1,
            &id.simulated_data1,
            id.fit_data1_validation_pct,
        ),
        (2u8, &id.data2, &id.simulated_data2, id.fit_data2_pct),
    ] {
        for (k, model_angle_deg) in simulated.iter().enumerate() {
            let (Some(input), Some(output)) = (data.log.get(k), data.log.get(k + lag)) else {
                break;
            };
            out.send(FitSample {
                header: frsba_pipeline::convert::header(k as u64, 0, sample_hz, SourceId::Ident),
                time_s: input.time_s,
                pressure_kpa: input.pressure_kpa,
                angle_deg: output.angle_deg,
                model_angle_deg: *model_angle_deg,
                fit_pct,
                record,
                ..FitSample::default()
            })?;
        }
    }
    Ok(())
}

/// Run the job against the services of `bus`'s domain.
pub fn run(bus: &Bus<ipc::Service>, configs: &ConfigSet, job: &Job) -> Result<JobResult, JobError> {
    let study = &configs.study;
    let trajectory =
        configs
            .trajectories
            .get(&job.trajectory)
            .ok_or_else(|| JobError::UnknownTrajectory {
                name: job.trajectory.clone(),
                known: configs.trajectories.names().collect::<Vec<_>>().join(", "),
            })?;
    // On a hardware rig the identification's episodes run in real time (`IpcRunner::attach`).
    let mut runner = IpcRunner::attach(bus, configs)?;
    runner.orchestrator().set_fault(job.fault.clone());
    if job.progress {
        runner
            .orchestrator()
            .set_progress(Some(frsba_orchestrator::orchestrator::ProgressFn(
                Box::new(|what, done_s, total_s, elapsed_s| {
                    let line = frsba_study::progress::line(what, done_s, total_s, elapsed_s);
                    frsba_wire::say_stdout!("ident: {line}");
                }),
            )));
    }
    // Created now, long before the burst of fit samples, so every sink is connected to it by
    // then (see `frsba_wire::Delivery::Lossless`).
    let fit_out = bus.outbox::<FitSample>(topic::FIT, &[])?;
    // A rig of real (or emulated) hardware runs in real time only: its identification too.
    let hardware = !configs.rig.is_simulated();
    let rig_error = |what| JobError::Rig {
        rig: configs.rig.rig.description.clone(),
        what,
    };
    if hardware && !job.realtime {
        return Err(rig_error(
            "real hardware runs in real time only: --clock realtime",
        ));
    }
    let (identification, model_file) = match &job.model {
        Some(path) => {
            let file = frsba_ident::ModelFile::load(path).map_err(|source| JobError::Model {
                path: path.clone(),
                source,
            })?;
            frsba_wire::say_stdout!("ident: model {}", path.display());
            (None, file)
        }
        None => {
            let id = identify(&mut runner, configs, job, &fit_out)?;
            let file = id.model_file.clone();
            (Some(id), file)
        }
    };
    let model = frsba_study::identification::controller_model(&model_file);
    // On hardware the relay (real time) runs only for the PID that needs it.
    let tuning = if hardware && job.controller != ControllerKind::Pid {
        None
    } else {
        let tuning = runner.relay(configs, job.seed)?;
        frsba_wire::say_stdout!(
            "ident: relay Ku {:.3} %/deg, Tu {:.4} s",
            tuning.result.ku,
            tuning.result.tu_s
        );
        Some(tuning)
    };
    let gains = tuning.as_ref().map_or(
        frsba_control::PidGains {
            kp: 0.0,
            ki: 0.0,
            kd: 0.0,
        },
        |t| t.gains_for(trajectory),
    );
    let duration_s = job.duration_s.unwrap_or_else(|| trajectory.duration_s());
    let started = std::time::Instant::now();
    let (run, deadline_misses, latency_us, wall_s) = if job.realtime {
        let (run, stats) = runner.track_realtime(
            job.controller,
            &model,
            gains,
            trajectory,
            duration_s,
            job.seed,
            study.comparison.skip_s,
        )?;
        frsba_wire::say_stdout!(
            "ident: real time: {} deadline misses, {} samples without command, latency µs p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}",
            stats.deadline_misses,
            stats.missing_commands,
            stats.latency_us.p50,
            stats.latency_us.p99,
            stats.latency_us.p999,
            stats.latency_us.max
        );
        (
            run,
            stats.deadline_misses,
            Some(stats.latency_us),
            stats.wall_s,
        )
    } else {
        let Some(tuning) = &tuning else {
            return Err(rig_error(
                "real hardware runs in real time only: --clock realtime",
            ));
        };
        let run = runner.track(
            job.controller,
            configs,
            job.seed,
            &model,
            tuning,
            trajectory,
            duration_s,
        )?;
        (run, 0, None, started.elapsed().as_secs_f64())
    };
    frsba_wire::say_stdout!("{}", frsba_study::report::run_text(job.controller, &run));
    let restarts = runner.orchestrator().take_restarts();
    for r in &restarts {
        frsba_wire::say_stdout!(
            "ident: restart: {} replaced in {} at sample {} ({:.0} ms without samples)",
            r.process,
            r.what,
            r.at_sample,
            r.resumed_after_ms
        );
    }
    let json = RunJson::new(job.controller, &run);
    if let Some(dir) = &job.out {
        outputs::write_run(dir, &run, &json, &model_file)?;
        frsba_wire::say_stdout!("ident: wrote {}", dir.display());
    }
    if let Some(path) = &job.json {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            frsba_study::report::create_dir(parent)?;
        }
        let full = JobJson {
            run: json.clone(),
            deadline_misses,
            latency_us,
            wall_s,
            restarts: restarts.clone(),
        };
        frsba_study::report::write_json(path, &full)?;
    }
    Ok(JobResult {
        identification,
        tuning,
        run,
        json,
    })
}

/// The identification through the pipeline: valve bench, the staircase's placement, Data 1 and
/// Data 2, the model file; its records published with the model's output (Fig. 3).
fn identify(
    runner: &mut IpcRunner,
    configs: &ConfigSet,
    job: &Job,
    fit_out: &frsba_wire::Outbox<ipc::Service, FitSample>,
) -> Result<Identification, JobError> {
    let study = &configs.study;
    tracing::info!(
        "valve bench ({} conditions)",
        study.valve_bench.conditions_kpa.len()
    );
    let bench = valve_bench(runner, configs, job.seed)?;
    let (_, placement) = frsba_study::placement::measure(runner, configs, job.seed, &bench)?;
    tracing::info!(
        "Data 1 ({} s) and Data 2 ({} s) through the pipeline: {}",
        study.data1.duration_s,
        study.data2.duration_s,
        placement.message()
    );
    let identification = identify_plant_with(
        runner,
        configs,
        job.seed,
        &bench,
        &placement,
        &outputs::timestamp(),
    )?;
    frsba_wire::say_stdout!("ident: {}", identification.summary());
    for w in identification.warnings() {
        tracing::warn!("{w}");
    }
    publish_fit(
        fit_out,
        &identification,
        frsba_study::identification::output_lag(&configs.sensors),
        study.timing.sample_hz,
    )?;
    Ok(identification)
}

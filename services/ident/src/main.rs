//! `frsba-ident`: identification through the running pipeline, then one tracking run
//! (`service_ident::job`). It ends when the job is done: process-compose's `exit_on_end`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::bail;
use frsba_pipeline::args::{Clock, Controller};
use frsba_pipeline::{Role, Started};
use frsba_stages::ControllerKind;

/// The job's own arguments, beside the common service ones.
#[derive(Debug, clap::Args)]
struct JobArgs {
    /// Controller of the tracking run.
    #[arg(long, env = "FRSBA_CONTROLLER", value_enum, default_value = "arc")]
    controller: Controller,
    /// Trajectory of the tracking run.
    #[arg(long, env = "FRSBA_TRAJECTORY", default_value = "T3")]
    trajectory: String,
    /// Tracking duration, s (default: the trajectory's own).
    #[arg(long, env = "FRSBA_DURATION_S", value_name = "S")]
    duration_s: Option<f64>,
    /// Sensor-noise seed of the simulated plant (default: study.toml's first_seed).
    #[arg(long, env = "FRSBA_SEED")]
    seed: Option<u64>,
    /// Directory for run.csv, run.json, run.png and the model file.
    #[arg(long, env = "FRSBA_OUT", value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write the run JSON here.
    #[arg(long, env = "FRSBA_JSON", value_name = "FILE")]
    json: Option<PathBuf>,
    /// Clock of the tracking run.
    #[arg(long, env = "FRSBA_CLOCK", value_enum, default_value = "lockstep")]
    clock: Clock,
    /// Control with this model file instead of identifying the plant first.
    #[arg(long, env = "FRSBA_MODEL", value_name = "FILE")]
    model: Option<PathBuf>,
    /// Print progress lines (simulated time, %, ETA) while each experiment runs.
    #[arg(long, env = "FRSBA_PROGRESS", value_parser = clap::builder::BoolishValueParser::new())]
    progress: bool,
}

fn main() -> ExitCode {
    frsba_pipeline::start("ident", Role::Job, |s: Started<'_, JobArgs>| {
        let args = s.own;
        if let Some(d) = args.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            bail!("--duration-s {d}: must be a positive number of seconds");
        }
        frsba_wire::say_stdout!("ready");
        let job = service_ident::job::Job {
            controller: ControllerKind::from(args.controller),
            trajectory: args.trajectory.clone(),
            duration_s: args.duration_s,
            seed: args.seed.unwrap_or(s.configs.study.comparison.first_seed),
            out: args.out.clone(),
            json: args.json.clone(),
            realtime: args.clock == Clock::Realtime,
            model: args.model.clone(),
            progress: args.progress,
            fault: s.faults,
        };
        service_ident::job::run(s.bus, s.configs, &job)?;
        Ok(())
    })
}

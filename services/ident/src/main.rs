//! `frsba-ident`: identification through the running pipeline, then one tracking run
//! (`service_ident::job`). It ends when the job is done: process-compose's `exit_on_end`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context as _, bail};
use clap::Parser;
use frsba_pipeline::args::{Clock, Controller};
use frsba_stages::ControllerKind;

#[derive(Debug, Parser)]
#[command(
    name = "frsba-ident",
    about = "Identify the plant through the pipeline, then track a trajectory"
)]
struct Args {
    #[command(flatten)]
    service: frsba_pipeline::ServiceArgs,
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
    /// Print progress lines (simulated time, %, ETA) while each experiment runs.
    #[arg(long, env = "FRSBA_PROGRESS", value_parser = clap::builder::BoolishValueParser::new())]
    progress: bool,
}

fn main() -> ExitCode {
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    let args = Args::parse();
    let mut log = frsba_wire::logging::init("ident");
    let result = (|| -> anyhow::Result<()> {
        if let Some(d) = args.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            bail!("--duration-s {d}: must be a positive number of seconds");
        }
        let s = &args.service;
        let fault = s.injector("ident");
        let configs = frsba_stages::ConfigSet::load(&s.config, s.plant.as_deref())?;
        if let Some(cpu) = s.cpu {
            frsba_pipeline::pin_to_cpu(cpu)?;
        }
        let bus = frsba_wire::Bus::<iceoryx2::service::ipc::Service>::new(&s.domain, "ident")
            .context("cannot join the domain")?;
        log.publish_to::<iceoryx2::service::ipc::Service>(&s.domain);
        // A killed launcher takes the job with it (SIGTERM, whose default action ends it).
        frsba_wire::bus::stop_with_parent()
            .context("cannot ask for SIGTERM when the parent dies")?;
        frsba_wire::say_stdout!("ready");
        let job = service_ident::job::Job {
            controller: ControllerKind::from(args.controller),
            trajectory: args.trajectory.clone(),
            duration_s: args.duration_s,
            seed: args.seed.unwrap_or(configs.study.comparison.first_seed),
            out: args.out.clone(),
            json: args.json.clone(),
            realtime: args.clock == Clock::Realtime,
            progress: args.progress,
            fault,
        };
        service_ident::job::run(&bus, &configs, &job)?;
        Ok(())
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

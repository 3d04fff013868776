//! `frsba-recorder`: writes every topic of the domain into `<out>/recording.mcap` (a restarted
//! recorder starts `recording.1.mcap`, …) until SIGINT/SIGTERM (`service_recorder`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Parser;
use frsba_record::replay::CONFIG_FILES;
use service_recorder::{RecorderOptions, record};

#[derive(Debug, Parser)]
#[command(
    name = "frsba-recorder",
    about = "Record every topic of the pipeline into MCAP segments"
)]
struct Args {
    #[command(flatten)]
    service: frsba_pipeline::ServiceArgs,
    /// Run directory: the segments go here.
    #[arg(long, env = "FRSBA_OUT", value_name = "DIR")]
    out: PathBuf,
}

fn main() -> ExitCode {
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    let args = Args::parse();
    let mut log = frsba_wire::logging::init("recorder");
    let result = (|| -> anyhow::Result<()> {
        let s = &args.service;
        let fault = s.injector("recorder");
        // Load the configuration as every service does: a bad file fails here, by name.
        let configs = frsba_stages::ConfigSet::load(&s.config, s.plant.as_deref())?;
        let attach = CONFIG_FILES
            .iter()
            .map(|name| {
                let path = if *name == "plant.toml" {
                    configs.plant_path.clone()
                } else {
                    s.config.join(name)
                };
                (name.to_string(), path)
            })
            .collect();
        // A sink yields to the control chain.
        frsba_pipeline::yield_to_the_chain()?;
        if let Some(cpu) = s.cpu {
            frsba_pipeline::pin_to_cpu(cpu)?;
        }
        let bus =
            frsba_wire::Bus::<iceoryx2::service::ipc::Service>::for_sink(&s.domain, "recorder")
                .context("cannot join the domain")?;
        log.publish_to::<iceoryx2::service::ipc::Service>(&s.domain);
        let options = RecorderOptions {
            out_dir: args.out.clone(),
            attach,
            fault,
        };
        let report = record(&bus, &options, |path| {
            frsba_wire::say_stdout!("ready");
            tracing::info!("writing {}", path.display());
        })?;
        let lost = report.gaps.total_lost();
        let level = if lost > 0 {
            tracing::Level::WARN
        } else {
            tracing::Level::INFO
        };
        let summary = format!(
            "{} messages in {}; {lost} lost{}",
            report.messages,
            report
                .paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            frsba_wire::topic::ALL
                .iter()
                .filter(|t| report.gaps.lost(t) > 0)
                .map(|t| format!(" ({t}: {})", report.gaps.lost(t)))
                .collect::<String>()
        );
        if level == tracing::Level::WARN {
            tracing::warn!("{summary}");
        } else {
            tracing::info!("{summary}");
        }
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

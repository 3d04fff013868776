//! `frsba-recorder`: writes every topic of the domain into `<out>/recording.mcap` (a restarted
//! recorder starts `recording.1.mcap`, …) until SIGINT/SIGTERM (`service_recorder`).

use std::path::PathBuf;
use std::process::ExitCode;

use frsba_record::replay::CONFIG_FILES;
use frsba_service::{Joined, Role};
use service_recorder::{RecorderOptions, record};

/// The recorder's own arguments, beside the common service ones.
#[derive(Debug, clap::Args)]
struct RecorderArgs {
    /// Run directory: the segments go here.
    #[arg(long, env = "FRSBA_OUT", value_name = "DIR")]
    out: PathBuf,
}

fn main() -> ExitCode {
    frsba_service::start("recorder", Role::Sink, |s: Joined<'_, RecorderArgs>| {
        // The configuration files the run used travel in the recording (the services that run
        // from them validate them; the recorder stores them as they are).
        let attach = CONFIG_FILES
            .iter()
            .map(|name| {
                let path = match (&s.service.plant, *name) {
                    (Some(plant), "plant.toml") => plant.clone(),
                    _ => s.service.config.join(name),
                };
                (name.to_string(), path)
            })
            .collect();
        let options = RecorderOptions {
            out_dir: s.own.out.clone(),
            attach,
            fault: s.faults,
        };
        let report = record(s.bus, &options, |path| {
            frsba_wire::say_stdout!("ready");
            tracing::info!("writing {}", path.display());
        })?;
        let lost = report.gaps.total_lost();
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
                .chain([&frsba_wire::topic::LOG])
                .filter(|t| report.gaps.lost(t) > 0)
                .map(|t| format!(" ({t}: {})", report.gaps.lost(t)))
                .collect::<String>()
        );
        if lost > 0 {
            tracing::warn!("{summary}");
        } else {
            tracing::info!("{summary}");
        }
        Ok(())
    })
}

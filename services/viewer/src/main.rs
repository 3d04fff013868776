//! `frsba-viewer`: see the `service_viewer` library (the Rerun sink of the pipeline).

use std::process::ExitCode;

use anyhow::Context as _;
use clap::Parser;
use service_viewer::cli::Args;

fn main() -> ExitCode {
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    let args = Args::parse();
    // Its files are written without a footer on purpose (rerun-io/rerun#12623, README).
    let mut log = frsba_wire::logging::init_with("viewer", "re_log_encoding::rrd::file_sink=error");
    let result = (|| -> anyhow::Result<()> {
        let config = args.config()?;
        // A sink yields to the control chain (before Rerun starts its threads, so they inherit).
        frsba_pipeline::yield_to_the_chain()?;
        if let Some(cpu) = args.service.cpu {
            frsba_pipeline::pin_to_cpu(cpu)?;
        }
        let bus = frsba_wire::Bus::<iceoryx2::service::ipc::Service>::for_sink(
            &args.service.domain,
            frsba_pipeline::names::VIEWER,
        )
        .context("cannot join the domain")?;
        log.publish_to::<iceoryx2::service::ipc::Service>(&args.service.domain);
        service_viewer::service::run(&bus, &config)?;
        Ok(())
    })();
    match result {
        Ok(()) => {
            tracing::info!("stopped");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

//! `frsba-viewer`: see the `service_viewer` library (the Rerun sink of the pipeline).

use std::process::ExitCode;

use frsba_service::{Process, Role};
use service_viewer::cli::{ABOUT, AFTER_HELP, ViewerArgs};

fn main() -> ExitCode {
    let process = Process::new("viewer", Role::Sink)
        .about(ABOUT)
        .after_help(AFTER_HELP)
        // Its files are written without a footer on purpose (rerun-io/rerun#12623, README).
        .log_defaults("re_log_encoding::rrd::file_sink=error");
    frsba_service::launch(
        process,
        // A bad output fails before the viewer joins the domain.
        |service, args: &ViewerArgs| Ok(args.config(service)?),
        |s, config| {
            service_viewer::service::run(s.bus, &config, s.faults)?;
            tracing::info!("stopped");
            Ok(())
        },
    )
}

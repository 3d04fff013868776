//! `frsba-controller`: see `frsba_pipeline::services::controller`. `--kind` makes it track with
//! that controller whatever the episode names (a swap mid-run).

use std::process::ExitCode;

use clap::Parser;
use frsba_stages::ControllerKind;

#[derive(Debug, Parser)]
#[command(
    name = "frsba-controller",
    about = "ARC, SMC or PID; the pressure loop; the relay tuner"
)]
struct Args {
    #[command(flatten)]
    service: frsba_pipeline::ServiceArgs,
    /// Track with this controller (arc, smc, pid) instead of the episode's.
    #[arg(long)]
    kind: Option<String>,
}

fn main() -> ExitCode {
    // Owner-only files and directories, whatever the caller's umask (docs/security.md).
    frsba_config::private::restrict_umask();
    let args = Args::parse();
    let result = (|| -> Result<(), String> {
        let kind = match &args.kind {
            None => None,
            Some(k) => Some(
                ControllerKind::parse(k)
                    .ok_or_else(|| format!("--kind {k}: must be arc, smc or pid"))?,
            ),
        };
        let s = &args.service;
        if let Some(cpu) = s.cpu {
            frsba_pipeline::pin_to_cpu(cpu)?;
        }
        let configs = frsba_stages::ConfigSet::load(&s.config, s.plant.as_deref())
            .map_err(|e| e.to_string())?;
        let mut faults = s.injector("controller");
        let bus = frsba_wire::Bus::<iceoryx2::service::ipc::Service>::for_service(
            &s.domain,
            "controller",
        )
        .map_err(|e| e.to_string())?;
        frsba_pipeline::services::controller_as(&bus, &configs, &mut faults, kind)
            .map_err(|e| e.to_string())
    })();
    match result {
        Ok(()) => {
            frsba_wire::say!("controller: stopped");
            ExitCode::SUCCESS
        }
        Err(message) => {
            frsba_wire::say!("controller: error: {message}");
            ExitCode::FAILURE
        }
    }
}

//! A minimal `frsba up`: load a process-compose file, supervise it, exit with the run's code.
//!
//! `cargo run --release -p frsba-launch --example up -- [process-compose.yaml]`
//!
//! The file's substitutions FRSBA_BIN_DIR and FRSBA_OUT are taken from the environment when
//! set (only these, named here, so the dependency is visible). The programs' own variables
//! (FRSBA_CONFIG, FRSBA_DOMAIN, …: the file's header) reach them as the rest of the
//! environment does, inherited.

use std::path::PathBuf;
use std::process::ExitCode;

use frsba_launch::{StopSignal, Supervisor, Vars, install_signal_handlers, load};

fn main() -> ExitCode {
    let path = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "process-compose.yaml".into()),
    );
    let loaded = match load(&path) {
        Ok(loaded) => loaded,
        Err(e) => {
            eprintln!("frsba up: {e}");
            return ExitCode::from(2);
        }
    };
    for key in &loaded.ignored {
        eprintln!(
            "frsba up: note: {}:{}: `{}` is process-compose's, ignored by frsba up",
            path.display(),
            key.line,
            key.field
        );
    }
    let mut vars = Vars::new();
    for name in ["FRSBA_BIN_DIR", "FRSBA_OUT"] {
        if let Ok(value) = std::env::var(name) {
            vars.insert(name.to_string(), value);
        }
    }
    let plan = match loaded.plan(&vars) {
        Ok(plan) => plan,
        Err(e) => {
            eprintln!("frsba up: {e}");
            return ExitCode::from(2);
        }
    };
    let stop = StopSignal::new();
    let _guard = match install_signal_handlers(&stop) {
        Ok(guard) => guard,
        Err(e) => {
            eprintln!("frsba up: cannot install signal handlers: {e}");
            return ExitCode::from(2);
        }
    };
    let mut supervisor = Supervisor::new(plan).with_stop_signal(stop);
    supervisor.on_all_stopped(Box::new(|| eprintln!("frsba up: every process reaped")));
    match supervisor.run() {
        Ok(report) => {
            eprintln!("frsba up: {}", report.summary());
            ExitCode::from(u8::try_from(report.exit_code()).unwrap_or(1))
        }
        Err(e) => {
            eprintln!("frsba up: {e}");
            ExitCode::FAILURE
        }
    }
}

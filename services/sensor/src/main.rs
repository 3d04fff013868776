//! `frsba-sensor`: see `frsba_pipeline::services::sensor`.

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("sensor", frsba_pipeline::services::sensor)
}

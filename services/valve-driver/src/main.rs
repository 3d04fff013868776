//! `frsba-valve-driver`: see `frsba_pipeline::services::valve_driver`.

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("valve-driver", frsba_pipeline::services::valve_driver)
}

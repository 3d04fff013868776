//! `frsba-controller`: see `frsba_pipeline::services::controller`.

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("controller", frsba_pipeline::services::controller)
}

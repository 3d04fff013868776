//! `frsba-controller`: the controller service ([`service_controller::run`]).

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main_with("controller", service_controller::run)
}

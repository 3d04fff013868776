//! `frsba-valve-driver`: the valve-driver service ([`service_valve_driver::run`]).

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("valve-driver", service_valve_driver::run)
}

//! `frsba-sensor`: the sensor service ([`service_sensor::run`]).

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("sensor", service_sensor::run)
}

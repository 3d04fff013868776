//! `frsba-plant-sim`: the plant-sim service ([`service_plant_sim::run`]).

fn main() -> std::process::ExitCode {
    frsba_pipeline::service_main("plant-sim", service_plant_sim::run)
}
